"""The price of not knowing: manipulation actions with partial views over those with the true scene.

Every stress episode (:mod:`experiments.ladder`) is run twice on the same
scene with the same planner: once with the cameras' view (the ``real`` run)
and once clairvoyant (``sim.perception.clairvoyant``: every object at its
true pose, no shadows). Its price is

    real manipulation actions / clairvoyant manipulation actions

where manipulation actions are the ``pick``, ``place`` and ``stack`` actions
the agent attempted (moves and senses do not count). A price exists only
when both runs succeeded and the clairvoyant one used at least one action;
every other case has a :class:`PriceStatus` naming why, and is counted, never
divided.

Pure functions of episode records, shared by the stress cell and its report.
"""

from __future__ import annotations

import statistics
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

__all__ = [
    "MANIPULATION_ACTIONS",
    "PriceStatus",
    "Price",
    "StepPrice",
    "manipulation_actions",
    "price_of_not_knowing",
    "record_price",
    "step_price",
]

#: Plan actions that count as manipulation (the record's ``plan`` holds ``(pick occ0 ...)``).
MANIPULATION_ACTIONS = ("pick", "place", "stack")


class PriceStatus(StrEnum):
    """Whether an episode has a price, and if not, why not.

    ``ok``: both runs succeeded, the clairvoyant one with >= 1 action.
    ``real_failed``: the real run did not succeed (its actions solve nothing).
    ``clairvoyant_failed``: the real run succeeded, the clairvoyant one did not.
    ``clairvoyant_zero``: the clairvoyant run succeeded without a manipulation
    action (the goal held at the start): no ratio.
    ``no_clairvoyant``: the record carries no clairvoyant run (a killed cell,
    or a scene that could not be generated).
    """

    OK = "ok"
    REAL_FAILED = "real_failed"
    CLAIRVOYANT_FAILED = "clairvoyant_failed"
    CLAIRVOYANT_ZERO = "clairvoyant_zero"
    NO_CLAIRVOYANT = "no_clairvoyant"


@dataclass(frozen=True)
class Price:
    """The price of one episode.

    Attributes:
        real_actions: manipulation actions of the real run.
        clairvoyant_actions: those of the clairvoyant run, or None without one.
        ratio: real / clairvoyant when ``status`` is ``ok``, else None.
        status: see :class:`PriceStatus`.
    """

    real_actions: int
    clairvoyant_actions: int | None
    ratio: float | None
    status: PriceStatus


def manipulation_actions(plan: Iterable[Any] | None) -> int:
    """Pick, place and stack actions in an executed plan (strings like ``(pick occ0 b2 g1 q3)``)."""
    count = 0
    for action in plan or ():
        words = str(action).strip().lstrip("(").split()
        count += bool(words) and words[0] in MANIPULATION_ACTIONS
    return count


def price_of_not_knowing(
    real_success: bool,
    real_actions: int,
    clairvoyant_success: bool | None,
    clairvoyant_actions: int | None,
) -> Price:
    """The price of one episode from both runs' outcomes (None: no clairvoyant run)."""
    if clairvoyant_success is None or clairvoyant_actions is None:
        status = PriceStatus.NO_CLAIRVOYANT
    elif not real_success:
        status = PriceStatus.REAL_FAILED
    elif not clairvoyant_success:
        status = PriceStatus.CLAIRVOYANT_FAILED
    elif clairvoyant_actions == 0:
        status = PriceStatus.CLAIRVOYANT_ZERO
    else:
        return Price(
            real_actions, clairvoyant_actions, real_actions / clairvoyant_actions, PriceStatus.OK
        )
    return Price(real_actions, clairvoyant_actions, None, status)


def record_price(record: Mapping[str, Any]) -> Price:
    """The price of a stress record (its ``clairvoyant`` run; the real run is the record)."""
    real = record.get("manipulation_actions")
    if not isinstance(real, int) or isinstance(real, bool):
        real = manipulation_actions(
            record.get("plan") if isinstance(record.get("plan"), list) else []
        )
    seer = record.get("clairvoyant")
    if not isinstance(seer, Mapping):
        return price_of_not_knowing(bool(record.get("success")), real, None, None)
    actions = seer.get("manipulation_actions")
    actions = actions if isinstance(actions, int) and not isinstance(actions, bool) else None
    return price_of_not_knowing(
        bool(record.get("success")), real, bool(seer.get("success")), actions
    )


@dataclass(frozen=True)
class StepPrice:
    """The price over the episodes of one step.

    Attributes:
        mean: mean ratio over the episodes with a price, or None without any.
        n: episodes with a price.
        statuses: every episode's status, counted.
    """

    mean: float | None
    n: int
    statuses: Counter = field(default_factory=Counter)

    def explained(self) -> str:
        """The episodes without a price, by reason (``2 real_failed, 1 clairvoyant_failed``)."""
        parts = [f"{n} {s}" for s, n in self.statuses.most_common() if s != PriceStatus.OK]
        return ", ".join(parts)


def step_price(records: Sequence[Mapping[str, Any]]) -> StepPrice:
    """The mean price of ``records`` and the status of each (see :class:`PriceStatus`)."""
    prices = [record_price(r) for r in records]
    ratios = [p.ratio for p in prices if p.ratio is not None]
    statuses = Counter(str(p.status) for p in prices)
    return StepPrice(statistics.fmean(ratios) if ratios else None, len(ratios), statuses)
