import math

import pytest

from boxels import PartitionSettings
from boxels.errors import PartitionError
from boxels.partition import build_partition
from boxels.scene import CameraSpec, ObjectSpec, SceneSpec, Workspace
from boxels.settings import AUTO_MARGIN, MIN_LEAF

WS = Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))
FRONT = CameraSpec("front", (1.35, 0.0, 0.60), (0.5, 0.0, 0.0), fovy=50)
CUBE = ObjectSpec("a", (0.06, 0.08, 0.05), (0.5, 0.0, 0.025))


def _scene(objects=(CUBE,)):
    return SceneSpec(workspace=WS, table_height=0.0, cameras=(FRONT,), objects=tuple(objects))


@pytest.mark.parametrize(
    "name, strategy, mbs",
    [
        ("semantic", "semantic", None),
        ("semantic+mbs0.05", "semantic", 0.05),
        ("semantic+mbs0.125", "semantic", 0.125),
        ("uniform", "uniform", None),
        ("uniform+mbs0.2", "uniform", 0.2),
    ],
)
def test_variant_names_round_trip(name, strategy, mbs):
    s = PartitionSettings.from_variant(name)
    assert (s.strategy, s.min_boxel_size, s.leaf) == (strategy, mbs, None)
    assert s.variant == name
    assert PartitionSettings.from_variant(s.variant) == s
    assert PartitionSettings.from_variant(name, leaf=0.02).leaf == 0.02


@pytest.mark.parametrize(
    "name, field",
    [
        ("voxel", "variant"),
        ("semantic+", "variant"),
        ("semantic+mbs", "variant"),
        ("Semantic", "variant"),
        (" semantic", "variant"),
        ("semantic+mbs0.05+x", "min_boxel_size"),
        ("semantic+mbsfoo", "min_boxel_size"),
        ("semantic+mbs-1", "min_boxel_size"),
        ("semantic+mbsnan", "min_boxel_size"),
        ("semantic+mbs0.00001", "min_boxel_size"),
        (None, "variant"),
    ],
)
def test_bad_variant_names_name_the_field(name, field):
    with pytest.raises(PartitionError) as exc:
        PartitionSettings.from_variant(name)
    assert exc.value.field == field
    if field == "variant":
        assert "allowed forms: semantic, semantic+mbs<metres>, uniform, uniform+mbs<metres>" in str(
            exc.value
        )


@pytest.mark.parametrize(
    "kwargs, field, message",
    [
        ({"strategy": "voxel"}, "strategy", "unknown strategy 'voxel'; allowed: semantic, uniform"),
        ({"leaf": -0.1}, "leaf", "must be >= 0.0001 m"),
        ({"leaf": math.inf}, "leaf", "must be a finite number of metres"),
        ({"leaf": 10**400}, "leaf", "must be a finite number of metres"),
        ({"leaf": True}, "leaf", "must be a finite number of metres"),
        ({"min_boxel_size": 0.0}, "min_boxel_size", "must be >= 0.0001 m"),
        ({"free_merge": "glue"}, "free_merge", "allowed: faces, maximal"),
        ({"leaf_rule": "median"}, "leaf_rule", "allowed: smallest, largest"),
        ({"n_slabs": 0}, "n_slabs", "must be an integer >= 1"),
        ({"n_slabs": 2.0}, "n_slabs", "must be an integer >= 1"),
        ({"waste": -1.0}, "waste", "must be >= 0"),
        ({"cell_budget": 0}, "cell_budget", "must be an integer >= 1"),
        ({"view_cell": 1e-5}, "view_cell", "must be >= 0.001 m"),
    ],
)
def test_validated_once_on_construction(kwargs, field, message):
    with pytest.raises(PartitionError) as exc:
        PartitionSettings(**kwargs)
    assert exc.value.field == field
    assert str(exc.value).startswith(f"{field}: ") and message in str(exc.value)


def test_auto_is_none_and_numbers_are_floats():
    assert PartitionSettings(leaf="auto").leaf is None
    s = PartitionSettings(leaf=1, min_boxel_size=MIN_LEAF)
    assert isinstance(s.leaf, float) and s.leaf == 1.0


def test_effective_leaf_auto_and_floor():
    assert PartitionSettings().effective_leaf(_scene()) == pytest.approx(0.08 + AUTO_MARGIN)
    assert PartitionSettings().effective_leaf(_scene(())) == 0.10
    assert PartitionSettings(leaf=0.01, min_boxel_size=0.05).effective_leaf(_scene()) == 0.05
    assert PartitionSettings(min_boxel_size=0.05).effective_leaf(_scene()) == pytest.approx(0.09)


def test_partition_keeps_requested_and_effective_leaf_apart():
    s = PartitionSettings.from_variant("semantic+mbs0.05")
    p = build_partition(_scene(), settings=s)
    assert p.settings is s
    assert p.leaf == pytest.approx(0.09)  # auto (8 cm footprint + 1 cm) above the 5 cm floor
    assert p.stats["leaf_requested"] is None
    assert p.stats["leaf_effective"] == p.leaf
    assert p.stats["settings"] == s.to_dict()
    d = p.to_dict()
    assert d["leaf"] == p.leaf and d["settings"]["leaf"] is None
    assert d["settings"]["min_boxel_size"] == 0.05


def test_keywords_and_settings_build_the_same_partition():
    scene = _scene()
    by_kw = build_partition(scene, "uniform", 0.05, None, n_slabs=2, leaf_rule="largest")
    s = PartitionSettings("uniform", 0.05, n_slabs=2, leaf_rule="largest")
    by_settings = build_partition(scene, settings=s)
    assert by_kw == by_settings and by_kw.settings == s


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"strategy": "uniform"}, "strategy"),
        ({"leaf": 0.05}, "leaf"),
        ({"min_boxel_size": 0.05}, "min_boxel_size"),
        ({"n_slabs": 3}, "n_slabs"),
        ({"free_merge": "maximal"}, "free_merge"),
    ],
)
def test_settings_refuse_other_partition_keywords(kwargs, field):
    with pytest.raises(PartitionError, match="given together with settings=") as exc:
        build_partition(_scene(), settings=PartitionSettings(), **kwargs)
    assert exc.value.field == field


def test_settings_must_be_partition_settings():
    with pytest.raises(PartitionError, match="expected a PartitionSettings, got dict"):
        build_partition(_scene(), settings={"strategy": "uniform"})


def test_settings_dict_round_trip():
    s = PartitionSettings("uniform", 0.02, 0.03, n_slabs=2)
    assert PartitionSettings.from_dict(s.to_dict()) == s
    with pytest.raises(PartitionError, match=r"settings.lef: unknown setting; allowed: "):
        PartitionSettings.from_dict({"lef": 0.1})
