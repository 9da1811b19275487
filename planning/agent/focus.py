"""Which unknown shadows one planner call is offered (beyond the thesis).

The thesis hands the planner every unknown shadow. In a cluttered scene that
is 80-200 shadows (12 occluders and their overlapping shadows), and every one
of them grounds ``sense`` actions, view-protection constraints on ``place``
and the hidden object's pick: each Fast Downward call grows with them, and so
does the Python side building its problem. Yet a plan senses one shadow, and
the cheapest ones are those behind few movable objects.

:func:`focus` ranks the unknown shadows by what uncovers them: the set ``S``
of objects whose current boxels block the shadow's view (the partition's
``blocks_view_at`` facts), cheapest first (fewest objects to move), and among
sets of the same size the one that uncovers the most unknown volume (every
unknown shadow whose blockers lie inside ``S``: moving those objects lets the
camera see all of it at once). It keeps whole groups (shadows with the same
blocker set) until ``size`` shadows are in. The planner is offered only
those; the belief itself never changes (the others stay unknown and come back
in later calls, see :class:`planning.agent.loop.SensePlanActAgent`'s ladder of
calls when a focused call finds no plan).

Shadows whose view an immovable object blocks (a shelf's board or wall, a
fixed occluder, an occluder no grasp can take where it stands; not the tray,
whose few shadows stay so that the thesis family's plans stay as they were),
and shadows no camera looks into (out of every frustum, no
occluder), can never be sensed by a fixed camera: no action moves the
blocker or the camera. Without a hand camera they are left out of every call
(:attr:`Focus.unseeable`), the full one included; that drops no plan, it only
spares Fast Downward proving that none of them can be sensed.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from planning.belief import Belief

__all__ = ["Focus", "focus", "FOCUS_SIZE", "FOCUS_MIN_UNKNOWN", "shadow_key"]

#: Shadows offered to a focused planner call (whole blocker groups, so it can be a few more).
FOCUS_SIZE = 16
#: A call is focused only when more unknown shadows than this are candidates
#: (the thesis family starts below it at difficulties 2-4: at most 25 candidates).
FOCUS_MIN_UNKNOWN = 32


def shadow_key(belief: Belief, shadow: str) -> tuple:
    """A shadow's box rounded to 1 mm: the same region across re-partitions."""
    b = belief.boxels[shadow]
    return tuple(round(v, 3) for v in (*b.lo, *b.hi))


@dataclass(frozen=True)
class Focus:
    """The shadows one planner call may sense.

    Attributes:
        shadows: the focused shadows (ids of the current partition), or None
            when the call is not focused (every candidate offered).
        candidates: every unknown shadow a sense could still uncover (the
            unseeable ones left out), in rank order.
        unseeable: unknown shadows an immovable or ungraspable object keeps
            from the fixed cameras, or that no camera looks into (left out of
            every call without a hand camera).
        blockers: shadow -> the objects whose current boxels block its view.
    """

    shadows: frozenset[str] | None
    candidates: tuple[str, ...]
    unseeable: frozenset[str]
    blockers: dict[str, frozenset[str]]

    def offered(self, full: bool = False) -> frozenset[str]:
        """The shadows a call is offered: the focus, or every candidate (``full``)."""
        if full or self.shadows is None:
            return frozenset(self.candidates)
        return self.shadows


def blockers_now(belief: Belief) -> dict[str, frozenset[str]]:
    """Unknown shadow -> the objects whose current boxels block its view."""
    unknown = set(belief.unknown_shadows)
    out: dict[str, set[str]] = {r: set() for r in unknown}
    for o, b, r in belief.partition.blocks_view_at:
        if r not in unknown or o not in belief.objects:
            continue
        where = belief.location(o)
        if where is not None and where == b:
            out[r].add(o)
    return {r: frozenset(s) for r, s in out.items()}


def focus(
    belief: Belief,
    *,
    size: int = FOCUS_SIZE,
    min_unknown: int = FOCUS_MIN_UNKNOWN,
    hand_camera: bool = False,
    tried: frozenset[tuple] = frozenset(),
    ungraspable: frozenset[str] = frozenset(),
) -> Focus:
    """Rank the unknown shadows and pick the ones the next planner call is offered.

    Args:
        belief: the current belief (its partition's ``blocks_view_at`` facts).
        size: shadows to offer in a focused call (whole groups).
        min_unknown: focus only when more candidates than this remain.
        hand_camera: the robot can look past any blocker: no shadow is unseeable.
        tried: shadow keys (:func:`shadow_key`) a focused call already found
            no plan for; they rank after every other candidate.
        ungraspable: movable objects no grasp can take where they stand
            (:meth:`planning.task.planner.TaskPlanner.ungraspable`): they block
            views like immovable ones.

    Returns:
        The :class:`Focus` (deterministic: ties broken by shadow id).
    """
    blockers = blockers_now(belief)
    # the tray is left out: its 2-4 shadows in find-and-tray-stack are few, and dropping them
    # would change the thesis family's plans (Fast Downward breaks ties differently)
    immovable = {n for n, o in belief.objects.items() if not o.movable and not o.is_tray}
    immovable |= ungraspable
    boxels = belief.boxels
    unseeable = frozenset(
        r
        for r, s in blockers.items()
        if not hand_camera
        # an immovable blocker stays; no occluder but out of view: no camera looks there
        and (s & immovable or (not boxels[r].occluders and boxels[r].out_of_view))
    )
    surface = belief.surface_ids()
    volume = {r: belief.boxels[r].box.volume for r in blockers}
    ranked = [r for r in blockers if r not in unseeable]
    groups: dict[frozenset[str], list[str]] = defaultdict(list)
    for r in ranked:
        if r in surface:  # a hidden object rests on a surface: only there can a pick follow
            groups[blockers[r]].append(r)
    # what moving a group's blockers uncovers: every unknown shadow whose blockers it holds
    payoff = {s: sum(volume[r] for r in ranked if blockers[r] <= s) for s in groups}

    def stale(s: frozenset[str]) -> bool:
        return all(shadow_key(belief, r) in tried for r in groups[s])

    order = sorted(groups, key=lambda s: (stale(s), len(s), -payoff[s], min(groups[s])))
    rank = {r: i for i, s in enumerate(order) for r in groups[s]}
    candidates = tuple(sorted(ranked, key=lambda r: (rank.get(r, len(order)), r)))
    if len(candidates) <= min_unknown:
        return Focus(None, candidates, unseeable, blockers)
    chosen: list[str] = []
    for s in order:
        if len(chosen) >= size:
            break
        chosen.extend(groups[s])
    return Focus(frozenset(chosen), candidates, unseeable, blockers)
