"""Episodes as a library: configure one, run it, get its record.

:func:`run_episode` generates the seeded scene, builds the physics world, runs
the sense-plan-act agent (:mod:`planning.agent.loop`) under a wall-clock
budget and returns an :class:`EpisodeResult` (the episode record of
``docs/usage.md``). An episode always ends in a record: failures of any layer
become an ``exit_reason`` (``error`` with the message), never a crash.

The command line over this module is :mod:`experiments.episode`; the runner's
cell function (:func:`experiments.runner.episode_cell`) calls it too.
"""

from __future__ import annotations

import functools
import math
import subprocess
import tempfile
import time
import traceback
from dataclasses import asdict, dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from boxels.errors import PartitionError
from boxels.hand_camera import CAMERA_SETTINGS, parse_cameras
from boxels.scene import GOAL_KINDS
from boxels.settings import PartitionSettings
from experiments.errors import SettingError
from planning.agent.focus import FOCUS_SIZE
from planning.agent.report import ExitReason
from sim.engines.registry import BACKENDS
from sim.perception.sensor import SensorModel
from sim.scenes import DEFAULT_FAMILY, FAMILIES, SceneGenerationError
from sim.scenes import difficulty_range as family_difficulty_range

__all__ = [
    "VARIANTS",
    "GOALS",
    "BACKEND_NAMES",
    "EpisodeConfig",
    "EpisodeResult",
    "EpisodeConfigError",
    "difficulty_range",
    "check_outputs",
    "run_episode",
    "variant_settings",
    "package_version",
    "code_version",
]

GOALS: tuple[str, ...] = GOAL_KINDS
VARIANTS = ("semantic", "semantic+mbs0.05", "uniform")
BACKEND_NAMES: tuple[str, ...] = BACKENDS


#: Perceptions an episode can run with (``clairvoyant``: the true scene, the stress baseline).
PERCEPTIONS = ("oracle", "depth", "clairvoyant")
#: Default depth noise [m at 1 m] of ``--perception depth``: the sensor model's.
DEFAULT_NOISE = SensorModel().sigma0


class EpisodeConfigError(SettingError):
    """An episode configuration field holds a value that is not allowed (``name`` is the field)."""


def difficulty_range(goal: str, family: str = DEFAULT_FAMILY) -> tuple[int, int]:
    """The difficulties ``family``'s generator accepts for ``goal``, ``(lowest, highest)``.

    Read from :mod:`sim.scenes` (the families own the limits), not copied here.

    Raises:
        SceneGenerationError: the family is unknown or has no such goal.
    """
    return family_difficulty_range(family, goal)


@dataclass(frozen=True)
class EpisodeConfig:
    """What one episode runs.

    Attributes:
        goal: ``holding``, ``stack`` or ``find-and-tray-stack``.
        difficulty: occluder count (search goals) or tower height (stack).
        seed: scene seed; the same seed gives the same scene.
        variant: ``semantic`` (auto leaf), ``semantic+mbs0.05`` (0.05 m
            minimum boxel size) or ``uniform`` (uniform free-space grid).
        leaf: force the free-space leaf size [m]; None = the variant's.
        budget: wall-clock budget for the whole episode [s]; it also bounds
            the time spent inside planner calls.
        backend: physics engine, ``mujoco`` or ``pybullet``.
        family: scene family (:data:`sim.scenes.FAMILIES`; ``thesis`` is the
            thesis's table).
        perception: ``oracle`` (ray casts at the true poses, the thesis's),
            ``depth`` (rendered depth and colour images, no simulator names) or
            ``clairvoyant`` (every object at its true pose, no shadows: the
            stress protocol's baseline, :mod:`sim.perception.clairvoyant`).
        noise: depth noise sigma at 1 m [m] for ``depth`` (0 = clean images).
        cameras: ``front`` (the fixed camera, the thesis's), ``hand`` (the
            wrist camera only) or ``front,hand`` (both; the planner chooses
            between looking and moving occluders). The hand camera needs
            oracle perception.
        focus: shadows a focused planner call is offered
            (:mod:`planning.agent.focus`); None offers every unknown shadow to
            every call, as the thesis does.
        export_pddl: directory where the domain, every problem and every plan
            are written as PDDL; None = not written.
        video: file (``.mp4`` needs imageio-ffmpeg, else ``.gif``) with the
            camera's view and the partition drawn over it; None = no video.
        rerun: Rerun recording (``.rrd``, needs rerun-sdk) of images, boxels,
            belief, arm and plan per step (:mod:`experiments.recording`); None = none.
    """

    goal: str
    difficulty: int
    seed: int
    variant: str = "semantic"
    leaf: float | None = None
    budget: float = 120.0
    backend: str = "mujoco"
    family: str = DEFAULT_FAMILY
    perception: str = "oracle"
    noise: float = DEFAULT_NOISE
    cameras: str = "front"
    focus: int | None = FOCUS_SIZE
    export_pddl: str | Path | None = None
    video: str | Path | None = None
    rerun: str | Path | None = None

    def __post_init__(self) -> None:
        if self.goal not in GOALS:
            raise EpisodeConfigError("goal", self.goal, f"allowed: {', '.join(GOALS)}")
        if self.variant not in VARIANTS:
            raise EpisodeConfigError("variant", self.variant, f"allowed: {', '.join(VARIANTS)}")
        if self.backend not in BACKEND_NAMES:
            raise EpisodeConfigError(
                "backend", self.backend, f"allowed: {', '.join(BACKEND_NAMES)}"
            )
        if self.perception not in PERCEPTIONS:
            raise EpisodeConfigError(
                "perception", self.perception, f"allowed: {', '.join(PERCEPTIONS)}"
            )
        if self.cameras not in CAMERA_SETTINGS:
            raise EpisodeConfigError(
                "cameras", self.cameras, f"allowed: {', '.join(CAMERA_SETTINGS)}"
            )
        if self.focus is not None and (
            isinstance(self.focus, bool) or not isinstance(self.focus, int) or self.focus < 1
        ):
            raise EpisodeConfigError("focus", self.focus, "allowed: an int >= 1, or None (off)")
        if "hand" in self.cameras and self.perception != "oracle":
            raise EpisodeConfigError(
                "cameras", self.cameras, "the hand camera works with --perception oracle only"
            )
        if (
            isinstance(self.noise, bool)
            or not isinstance(self.noise, (int, float))
            or not 0 <= self.noise <= 0.05
        ):
            raise EpisodeConfigError("noise", self.noise, "a depth noise in [0, 0.05] m at 1 m")
        for name in ("difficulty", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise EpisodeConfigError(name, v, "must be an integer")
        if self.family not in FAMILIES:
            raise EpisodeConfigError("family", self.family, f"allowed: {', '.join(FAMILIES)}")
        try:
            lo, hi = difficulty_range(self.goal, self.family)
        except SceneGenerationError as exc:
            raise EpisodeConfigError("goal", self.goal, str(exc)) from exc
        if not lo <= self.difficulty <= hi:
            where = "" if self.family == DEFAULT_FAMILY else f" in family {self.family}"
            raise EpisodeConfigError(
                "difficulty", self.difficulty, f"{self.goal} difficulties{where} are {lo}-{hi}"
            )
        if self.seed < 0:
            raise EpisodeConfigError("seed", self.seed, "seeds are integers >= 0")
        if not (
            isinstance(self.budget, (int, float)) and math.isfinite(self.budget) and self.budget > 0
        ):
            raise EpisodeConfigError(
                "budget", self.budget, "must be a finite number of seconds > 0"
            )
        try:  # the leaf is validated once, by the partition settings
            self.partition_settings()
        except PartitionError as exc:
            why = str(exc).removeprefix(f"{exc.field}: ")
            raise EpisodeConfigError(exc.field, getattr(self, exc.field, exc.value), why) from exc

    def partition_settings(self) -> PartitionSettings:
        """The settings every partition of this episode is built with."""
        return variant_settings(self.variant, self.leaf)


def _world(config: EpisodeConfig, backend: Any, scene: Any) -> Any:
    """The world the agent acts in: the backend seen through the configured perception."""
    if config.perception == "depth":
        from sim.perception.bodies import DepthSimWorld
        from sim.perception.depth import DepthPerception
        from sim.perception.sensor import SensorModel

        sensor = SensorModel.with_noise(float(config.noise))
        perception = DepthPerception(backend, scene.cameras, sensor=sensor, seed=config.seed)
        return DepthSimWorld(backend, scene.cameras, perception)
    from sim.world import SimWorld

    if config.perception == "clairvoyant":
        from sim.perception.clairvoyant import ClairvoyantPerception

        return SimWorld(backend, scene.cameras, ClairvoyantPerception(backend))
    fixed, hand = parse_cameras(config.cameras)
    return SimWorld(backend, scene.cameras if fixed else (), hand_camera=hand)


def check_outputs(config: EpisodeConfig) -> None:
    """Make sure the episode's output files can be written, before it runs.

    Creates the ``export_pddl`` directory and the video's directory (both are
    written to anyway) and tries a file in each.

    Raises:
        EpisodeConfigError: ``export_pddl`` or ``video`` cannot be written,
            with the operating system's reason.
    """
    targets = []
    if config.export_pddl is not None:
        targets.append(("export_pddl", Path(config.export_pddl), Path(config.export_pddl)))
    if config.video is not None:
        from experiments.episode_video import VideoError, video_path_for

        try:
            video = video_path_for(Path(config.video))
        except VideoError as exc:
            raise EpisodeConfigError("video", str(config.video), str(exc)) from exc
        targets.append(("video", Path(config.video), video.parent))
        if video.is_dir():
            raise EpisodeConfigError("video", str(config.video), "it is a directory; give a file")
    if config.rerun is not None:
        from experiments.recording import RerunRecorderError, check_rerun_path

        try:
            check_rerun_path(config.rerun)
        except RerunRecorderError as exc:
            raise EpisodeConfigError("rerun", str(config.rerun), str(exc)) from exc
    for name, given, directory in targets:
        if directory.exists() and not directory.is_dir():
            raise EpisodeConfigError(
                name, str(given), f"cannot write in {str(directory)!r}: Not a directory"
            )
        try:
            directory.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryFile(dir=directory):
                pass
        except OSError as exc:
            raise EpisodeConfigError(
                name, str(given), f"cannot write in {str(directory)!r}: {exc.strerror or exc}"
            ) from exc


def variant_settings(variant: str, leaf: float | None = None) -> PartitionSettings:
    """The partition settings of a variant (``semantic``, ``semantic+mbs0.05``, ``uniform``).

    The one place a variant name becomes settings
    (``boxels.settings.PartitionSettings.from_variant``); the settings are then
    carried unchanged to every partition of the episode.

    Args:
        variant: one of :data:`VARIANTS`.
        leaf: forced leaf size [m], or None for the automatic one.

    Raises:
        EpisodeConfigError: an unknown variant (the message lists the allowed ones).
    """
    if variant not in VARIANTS:
        raise EpisodeConfigError("variant", variant, f"allowed: {', '.join(VARIANTS)}")
    return PartitionSettings.from_variant(variant, leaf)


@dataclass
class EpisodeResult:
    """The record of one episode (the episode record of ``docs/usage.md``).

    Attributes:
        goal, variant, difficulty, seed, backend, family: what was run.
        success: the physics check confirmed the goal.
        exit_reason: why the episode ended (:class:`ExitReason`; its string
            value in :meth:`to_dict`).
        message: why it ended, in words (the error text for ``error``).
        planning_time_s: time inside planner calls, summed [s].
        wall_time_s: the whole episode, world building included [s].
        replans: planner calls after the first.
        planner_calls: planner calls in total.
        counts: boxel counts of the first partition {object, shadow, free_space}.
        init_facts: grounded initial facts of the first planner call.
        plan: the actions executed, in order, as PDDL-like strings.
        version: package version and git description.
        goal_spec: the scene's goal (target name, or the ``on`` pairs).
        final_state: physical snapshot at the end (sim.checks.final_state).
        budget_s: the wall-clock budget [s].
        leaf: the leaf size the first partition used [m] (the effective one).
        leaf_requested: the leaf asked for [m]; None = automatic.
        perception: ``oracle`` or ``depth``; noise: its depth noise [m at 1 m].
        partition_settings: every partition setting the episode used
            (``boxels.settings.PartitionSettings.to_dict``).
        cameras: the cameras the episode used (``front``, ``hand``, ``front,hand``).
        senses: sense actions executed (the fixed camera).
        looks: look actions executed (the hand camera).
        focus: the focus size the agent used (``EpisodeConfig.focus``; None: off).
        focused_calls: planner calls offered only the focused shadows
            (``planning.agent.focus``; 0 when no call had enough unknown shadows).
        repartitions: partitions built after the first.
        replan_reasons: the planner calls after the first, counted by reason
            (``planning.agent.report.ReplanReason`` values; they sum to ``replans``).
        fd_calls: Fast Downward calls inside all planner calls.
        refuted_plans: stream name -> plans Fast Downward found that a stream of
            that name refuted when they were bound (each one more call).
        events: the agent's log of observations and replans, in order.
    """

    goal: str
    variant: str
    difficulty: int
    seed: int
    backend: str
    family: str = DEFAULT_FAMILY
    success: bool = False
    exit_reason: ExitReason = ExitReason.ERROR
    message: str = ""
    planning_time_s: float = 0.0
    wall_time_s: float = 0.0
    replans: int = 0
    planner_calls: int = 0
    counts: dict[str, int] = field(
        default_factory=lambda: {"object": 0, "shadow": 0, "free_space": 0}
    )
    init_facts: int = 0
    plan: list[str] = field(default_factory=list)
    version: str = ""
    goal_spec: dict[str, Any] = field(default_factory=dict)
    final_state: dict[str, Any] = field(default_factory=dict)
    budget_s: float = 0.0
    leaf: float | None = None
    leaf_requested: float | None = None
    perception: str = "oracle"
    noise: float = 0.0
    partition_settings: dict[str, Any] = field(default_factory=dict)
    cameras: str = "front"
    focus: int | None = FOCUS_SIZE
    senses: int = 0
    looks: int = 0
    focused_calls: int = 0
    repartitions: int = 0
    replan_reasons: dict[str, int] = field(default_factory=dict)
    fd_calls: int = 0
    refuted_plans: dict[str, int] = field(default_factory=dict)
    events: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The record as plain JSON-able data."""
        return _jsonable(asdict(self))

    def summary(self) -> str:
        """A few readable lines for a terminal."""
        head = (
            f"{self.goal} d={self.difficulty} seed={self.seed} {self.variant} [{self.backend}]: "
            f"{self.exit_reason}{' (' + self.message + ')' if self.message else ''}"
        )
        c = self.counts
        lines = [
            head,
            f"  wall {self.wall_time_s:.2f} s, planning {self.planning_time_s:.2f} s in "
            f"{self.planner_calls} call(s) ({self.replans} replan(s)), {self.senses} sense(s), "
            f"{self.looks} look(s), "
            f"{self.repartitions} re-partition(s)",
            f"  boxels: {c.get('object', 0)} object, {c.get('shadow', 0)} shadow, "
            f"{c.get('free_space', 0)} free; init facts {self.init_facts}; leaf {self.leaf}",
            f"  plan executed ({len(self.plan)}): " + (" ; ".join(self.plan) if self.plan else "-"),
        ]
        return "\n".join(lines)


def _jsonable(value: Any) -> Any:
    """Numpy scalars/arrays and tuples to plain JSON types; non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, Enum):
        return value.value
    return value


@functools.cache
def package_version() -> str:
    """The installed package's version (``pyproject.toml``'s when not installed)."""
    try:
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("boxel-tamp")
        except PackageNotFoundError:
            return _pyproject_version()
    except Exception:  # pragma: no cover - metadata machinery itself broken
        return _pyproject_version()


def code_version() -> str:
    """Package version plus ``git describe`` of the source tree when available."""
    pkg = package_version()
    root = Path(__file__).resolve().parent.parent
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
        )
        if out.returncode == 0 and out.stdout.strip():
            return f"{pkg}+g{out.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return pkg


def _pyproject_version() -> str:
    path = Path(__file__).resolve().parent.parent / "pyproject.toml"
    try:
        import tomllib

        return str(tomllib.loads(path.read_text())["project"]["version"])
    except Exception:
        return "unknown"


def run_episode(config: EpisodeConfig, scene: Any = None, *, on_step: Any = None) -> EpisodeResult:
    """Run one episode and return its record; never raises for episode failures.

    Args:
        config: what to run (validated on construction).
        scene: a ground-truth ``SceneSpec`` to run instead of the generated
            one (constructed test scenes); its goal must match ``config.goal``.
        on_step: extra ``hook(partition, label)`` called after every executed
            action (after the video frame, if any).

    Returns:
        The :class:`EpisodeResult`; ``exit_reason == "error"`` carries the
        message of whatever failed (scene generation, world building,
        planning, execution).
    """
    t0 = time.monotonic()
    deadline = t0 + float(config.budget)
    settings = config.partition_settings()
    result = EpisodeResult(
        goal=config.goal,
        variant=config.variant,
        difficulty=config.difficulty,
        seed=config.seed,
        backend=config.backend,
        family=config.family,
        version=code_version(),
        budget_s=float(config.budget),
        leaf_requested=settings.leaf,
        perception=config.perception,
        noise=float(config.noise) if config.perception == "depth" else 0.0,
        partition_settings=settings.to_dict(),
        cameras=config.cameras,
        focus=config.focus,
    )
    backend = None
    recorder = None
    recording = None
    try:
        from planning.agent.loop import AgentConfig, SensePlanActAgent
        from sim.engines.registry import make_backend
        from sim.scenes import generate_scene

        check_outputs(config)  # an unwritable video or PDDL folder fails now, not at the end
        if scene is None:
            scene = generate_scene(
                config.goal, config.difficulty, config.seed, family=config.family
            )
        elif scene.goal.get("kind") != config.goal:
            raise EpisodeConfigError("scene.goal", scene.goal, f"its kind must be {config.goal!r}")
        else:
            scene.check_overlaps()  # a constructed ground truth: objects must not interpenetrate
        result.goal_spec = dict(scene.goal)
        backend = make_backend(config.backend, scene)
        if config.video is not None:
            from experiments.episode_video import VideoRecorder

            recorder = VideoRecorder(backend, scene, Path(config.video))
        if config.rerun is not None:
            from experiments.recording import RerunRecorder

            recording = RerunRecorder(backend, scene, config.rerun)
        world = _world(config, backend, scene)
        agent = SensePlanActAgent(
            recording.watch(world) if recording is not None else world,
            scene,
            AgentConfig(
                partition=settings,
                export_pddl=Path(config.export_pddl) if config.export_pddl else None,
                hand_camera="hand" in config.cameras,
                fixed_camera="front" in config.cameras,
                focus=config.focus,
            ),
            on_step=_hooks(
                recorder.capture if recorder is not None else None,
                recording.capture if recording is not None else None,
                on_step,
            ),
        )
        if recording is not None:
            recording.bind(agent)
        report = agent.run(deadline)
        result.exit_reason = ExitReason(report.exit_reason)
        result.success = result.exit_reason is ExitReason.SUCCESS
        result.message = report.message
        result.planning_time_s = report.planning_time_s
        result.replans = max(0, report.planner_calls - 1)
        result.planner_calls = report.planner_calls
        result.counts = dict(report.counts)
        result.init_facts = report.init_facts
        result.plan = list(report.plan)
        result.leaf = report.leaf
        result.senses = report.senses
        result.looks = report.looks
        result.focused_calls = report.focused_calls
        result.repartitions = report.repartitions
        result.replan_reasons = dict(report.replan_reasons)
        result.fd_calls = report.fd_calls
        result.refuted_plans = dict(report.refuted)
        result.events = list(report.events)
        result.final_state = report.final_state
    except Exception as exc:  # an episode always ends in a record
        result.exit_reason = ExitReason.ERROR
        result.success = False
        result.message = f"{type(exc).__name__}: {exc}"
        result.events.append(traceback.format_exc(limit=6))
    finally:
        if backend is not None and not result.final_state:
            result.final_state = _safe_final_state(backend)
        if recorder is not None:
            try:
                written = recorder.close()
                result.events.append(f"video: {written} ({len(recorder.frames)} frames)")
            except Exception as exc:
                result.events.append(f"video not written: {type(exc).__name__}: {exc}")
        if recording is not None:
            try:
                written = recording.close()
                result.events.append(f"rerun: {written} ({recording.steps} steps)")
            except Exception as exc:
                result.events.append(f"rerun recording not closed: {type(exc).__name__}: {exc}")
        if backend is not None:
            try:
                backend.close()
            except Exception:
                pass
        result.wall_time_s = time.monotonic() - t0
    return result


def _hooks(*hooks: Any) -> Any:
    """One step hook calling each of ``hooks`` that is not None, in order."""
    live = [h for h in hooks if h is not None]
    if not live:
        return None

    def call(partition: Any, label: str) -> None:
        for h in live:
            h(partition, label)

    return call


def _safe_final_state(backend: Any) -> dict[str, Any]:
    try:
        from sim.checks import final_state

        return final_state(backend)
    except Exception as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}
