"""The Boxel domain's ground task written straight in Fast Downward's SAS+ format.

Fast Downward's translator is generic: it parses PDDL, grounds it through a
Datalog model, compiles the quantified preconditions into axioms, looks for
invariants and writes ``output.sas``. At semantic scale that takes 40-80 ms
on this machine, against ~10 ms for the search itself. The domain never
changes, and its grounding is simple enough to do directly from our facts:

* Static predicates (every one no action changes: stream facts, boxel kinds,
  ``blocks_view_at``, ``boxel_fits``, ``on_surface``, ``is_tray``) are read
  from the facts and never become variables.
* ``move``, ``pick``, ``place`` and ``stack`` are grounded from their static
  stream facts (``motion`` with ``config_for_boxel``, ``kin_solution``,
  ``stack_kin``); ``sense`` (with an empty hand) from the shadows and the
  objects whose pose is unknown; ``look`` from the ``view_config`` facts whose
  ``view_clear_from`` holds. Preconditions that can never hold are dropped with their action:
  ``obj_pose_known`` and ``obj_at_boxel_KIF`` are only ever added, so an
  object known at the start stays known.
* ``view_clear(r)`` becomes a derived variable ``blocked(r)``, true when some
  ``obj_at_boxel(o, b)`` holds with ``blocks_view_at(o, b, r)``; the view
  protection of ``place`` becomes ``unknown(h, r)`` (``h``'s pose unknown and
  not known-not at ``r``), needed false for every ``r`` the cell blocks.
  Both are negation by failure: Fast Downward's default value of a derived
  variable is false, as the domain's stratified semantics requires.
* ``pick``'s ``forall x: when on(o, x)`` effects are grounded over the
  supports ``o`` can ever be on (the initial ``on`` and every ``stack_kin``);
  its ``grasp_blocked_by`` precondition over the static facts.

Every variable is binary, value 0 ``Atom p``, value 1 ``NegatedAtom p``, as
the translator names them. Adds win over deletes of the same atom (PDDL's
rule). :func:`tests.test_sas` checks the plans against unified-planning's
validator and the answers against Fast Downward's own translator.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from planning.errors import PlanningError
from planning.task.domain import ACTION_COSTS
from planning.task.problem import Fact, TaskFacts

__all__ = ["SasTask", "boxel_sas_task", "FLUENT_PREDICATES"]

# the predicates some action changes; every other one is static
FLUENT_PREDICATES = frozenset(
    {
        "is_free_space",
        "obj_at_boxel",
        "obj_at_boxel_KIF",
        "at_config",
        "handempty",
        "holding",
        "obj_pose_known",
        "on",
        "on_table",
        "clear",
        "just_moved",
    }
)

_TRUE, _FALSE = 0, 1  # value 0 is the atom, 1 its negation (the translator's order)
_NAME = re.compile(r"^[^\s()]+$")

Atom = tuple[str, ...]


@dataclass(frozen=True)
class SasTask:
    """One ground task.

    Attributes:
        text: the task in Fast Downward's SAS+ format (version 3).
        operators: number of operators.
        variables: number of state variables (derived ones included).
    """

    text: str
    operators: int
    variables: int


class _Builder:
    """Variables, operators and axioms as they are added; :meth:`text` writes them."""

    def __init__(self, init: set[Fact]):
        self.init = init
        self.index: dict[Atom, int] = {}
        self.names: list[str] = []
        self.layers: list[int] = []
        self.ops: list[str] = []
        self.rules: list[str] = []

    def var(self, atom: Atom, derived: bool = False) -> int:
        v = self.index.get(atom)
        if v is None:
            v = self.index[atom] = len(self.names)
            self.names.append(f"{atom[0]}({', '.join(atom[1:])})")
            self.layers.append(0 if derived else -1)
        return v

    def op(
        self,
        name: str,
        args: tuple[str, ...],
        pre: list[tuple[Atom, int]],
        eff: list[tuple[Atom, int]],
        cond: list[tuple[Atom, int, Atom, int]] = (),
        derived_pre: list[int] = (),
    ) -> None:
        """Add an operator; ``pre``/``eff`` hold (atom, value), ``cond`` (if atom, value, atom, value)."""
        pre_of = {self.var(a): val for a, val in pre}
        effects: dict[int, int] = {}
        for a, val in eff:  # adds win over deletes
            v = self.var(a)
            if effects.get(v) != _TRUE:
                effects[v] = val
        prevail = [(v, val) for v, val in pre_of.items() if v not in effects]
        prevail += [(v, _FALSE) for v in derived_pre]
        lines = [name + " " + " ".join(args), str(len(prevail))]
        lines += [f"{v} {val}" for v, val in prevail]
        lines.append(str(len(effects) + len(cond)))
        lines += [f"0 {v} {pre_of.get(v, -1)} {val}" for v, val in effects.items()]
        for ca, cval, a, val in cond:
            lines.append(f"1 {self.var(ca)} {cval} {self.var(a)} -1 {val}")
        lines.append(str(ACTION_COSTS[name]))
        self.ops.append("begin_operator\n" + "\n".join(lines) + "\nend_operator")

    def rule(self, body: list[tuple[Atom, int]], head: int) -> None:
        conds = [f"{self.var(a)} {val}" for a, val in body]
        self.rules.append(
            "begin_rule\n"
            + "\n".join([str(len(conds)), *conds, f"{head} {_FALSE} {_TRUE}"])
            + "\nend_rule"
        )

    def text(self, goal: list[Fact]) -> str:
        goal_vars = [self.var(tuple(g)) for g in goal]
        out = ["begin_version\n3\nend_version\nbegin_metric\n1\nend_metric", str(len(self.names))]
        for i, (name, layer) in enumerate(zip(self.names, self.layers, strict=True)):
            out.append(
                f"begin_variable\nvar{i}\n{layer}\n2\nAtom {name}\nNegatedAtom {name}\nend_variable"
            )
        out.append("0\nbegin_state")
        atoms = sorted(self.index, key=self.index.get)
        out += [
            str(_TRUE if self.layers[i] < 0 and a in self.init else _FALSE)
            for i, a in enumerate(atoms)
        ]
        out.append("end_state\nbegin_goal")
        out.append(str(len(goal_vars)))
        out += [f"{v} {_TRUE}" for v in goal_vars]
        out.append("end_goal")
        out.append(str(len(self.ops)))
        out += self.ops
        out.append(str(len(self.rules)))
        out += self.rules
        return "\n".join(out) + "\n"


def boxel_sas_task(
    tf: TaskFacts, protect_unknown_views: bool = True, fixed_camera: bool = True
) -> SasTask:
    """Ground ``tf`` over the Boxel domain (see the module doc) into a SAS+ task.

    Args:
        tf: objects, true initial facts and goal.
        protect_unknown_views: whether ``place`` keeps unknown shadows in view
            (:attr:`planning.task.domain.BoxelDomain.protect_unknown_views`).
        fixed_camera: whether ``sense`` exists (a fixed camera to sense with).

    Raises:
        PlanningError: a name Fast Downward cannot carry (blank or with parentheses).
    """
    for names in tf.objects.values():
        for n in names:
            if not _NAME.match(n):
                raise PlanningError(f"object name {n!r} holds blanks or parentheses")
    init = tf.init
    by_pred: dict[str, list[Fact]] = {}
    for f in sorted(init):  # a fixed operator order: the same plan on every run
        by_pred.setdefault(f[0], []).append(f)
    objs = tf.objects["Obj"]
    b = _Builder(init)
    T, F = _TRUE, _FALSE
    known = {f[1] for f in by_pred.get("obj_pose_known", ())}

    # sense ?o ?r: o's pose unknown, r a shadow o is not known-not at, r in view
    blockers: dict[str, list[tuple[str, str]]] = {}
    for _, o, cell, r in by_pred.get("blocks_view_at", ()):
        blockers.setdefault(r, []).append((o, cell))
    blocked: dict[str, int] = {}
    for o in objs if fixed_camera else ():
        if o in known:
            continue
        for _, r in by_pred.get("is_shadow", ()):
            if ("obj_at_boxel_KIF", o, r) in init:
                continue
            if r not in blocked:
                blocked[r] = b.var(("blocked", r), derived=True)
                for blocker, cell in blockers.get(r, ()):
                    b.rule([(("obj_at_boxel", blocker, cell), T)], blocked[r])
            b.op(
                "sense",
                (o, r),
                [
                    (("obj_at_boxel_KIF", o, r), F),
                    (("obj_pose_known", o), F),
                    (("handempty",), T),
                ],
                [
                    (("obj_at_boxel_KIF", o, r), T),
                    (("obj_at_boxel", o, r), T),
                    (("obj_pose_known", o), T),
                ],
                derived_pre=[blocked[r]],
            )

    # look ?o ?r ?q: at a view configuration of r whose sightlines the plan keeps clear
    clear_from = {(f[1], f[2]) for f in by_pred.get("view_clear_from", ())}
    shadows = {f[1] for f in by_pred.get("is_shadow", ())}
    for _, q, r in by_pred.get("view_config", ()):
        if (q, r) not in clear_from or r not in shadows:
            continue
        for o in objs:
            if o in known or ("obj_at_boxel_KIF", o, r) in init:
                continue
            b.op(
                "look",
                (o, r, q),
                [
                    (("at_config", q), T),
                    (("obj_at_boxel_KIF", o, r), F),
                    (("obj_pose_known", o), F),
                    (("handempty",), T),
                ],
                [
                    (("obj_at_boxel_KIF", o, r), T),
                    (("obj_at_boxel", o, r), T),
                    (("obj_pose_known", o), T),
                    (("just_moved",), F),
                ],
            )

    # move ?q1 ?q2 ?b ?t
    cells_of: dict[str, list[str]] = {}
    for _, q, cell in by_pred.get("config_for_boxel", ()):
        cells_of.setdefault(q, []).append(cell)
    _add_moves(b, by_pred.get("motion", ()), cells_of)

    # pick ?o ?b ?g ?q, with pick's forall x: when on(o, x) effects
    stack_kin = by_pred.get("stack_kin", ())
    supports: dict[str, set[str]] = {}
    for f in (*by_pred.get("on", ()), *stack_kin):
        supports.setdefault(f[1], set()).add(f[2])
    kin = by_pred.get("kin_solution", ())
    blocked_by: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for _, o, cell, x, c in by_pred.get("grasp_blocked_by", ()):
        blocked_by.setdefault((o, cell), []).append((x, c))
    for _, o, cell, g, q in kin:
        cond = []
        for x in sorted(supports.get(o, ())):
            cond.append((("on", o, x), T, ("on", o, x), F))
            cond.append((("on", o, x), T, ("clear", x), T))
        b.op(
            "pick",
            (o, cell, g, q),
            [
                (("handempty",), T),
                (("at_config", q), T),
                (("clear", o), T),
                (("obj_at_boxel_KIF", o, cell), T),
                (("obj_at_boxel", o, cell), T),
                *((("obj_at_boxel", x, c), F) for x, c in blocked_by.get((o, cell), ())),
            ],
            [
                (("holding", o), T),
                (("handempty",), F),
                (("just_moved",), F),
                (("obj_at_boxel", o, cell), F),
                (("on_table", o), F),
            ],
            cond,
        )

    # place ?o ?b ?g ?q
    unknown: dict[tuple[str, str], int] = {}
    cells_blocking = _cells_blocking(by_pred)
    for _, o, cell, g, q in kin:
        if ("on_surface", cell) not in init or ("boxel_fits", o, cell) not in init:
            continue
        derived_pre = []
        if protect_unknown_views:
            for r in cells_blocking.get((o, cell), ()):
                for h in objs:
                    if h in known or ("obj_at_boxel_KIF", h, r) in init:
                        continue  # known stays known: satisfied for ever
                    v = unknown.get((h, r))
                    if v is None:
                        v = unknown[(h, r)] = b.var(("unknown", h, r), derived=True)
                        b.rule([(("obj_pose_known", h), F), (("obj_at_boxel_KIF", h, r), F)], v)
                    derived_pre.append(v)
        b.op(
            "place",
            (o, cell, g, q),
            [(("holding", o), T), (("at_config", q), T), (("is_free_space", cell), T)],
            [
                (("handempty",), T),
                (("just_moved",), F),
                (("obj_at_boxel", o, cell), T),
                (("obj_at_boxel_KIF", o, cell), T),
                (("on_table", o), T),
                (("holding", o), F),
                (("is_free_space", cell), F),
            ],
            derived_pre=derived_pre,
        )

    # stack ?o ?s ?g ?q
    for _, o, s, g, q in stack_kin:
        b.op(
            "stack",
            (o, s, g, q),
            [(("holding", o), T), (("at_config", q), T), (("clear", s), T)],
            [
                (("handempty",), T),
                (("just_moved",), F),
                (("on", o, s), T),
                (("clear", o), T),
                (("obj_at_boxel", o, o), T),
                (("obj_at_boxel_KIF", o, o), T),
                (("holding", o), F),
                (("clear", s), F),
            ],
        )
    text = b.text(tf.goal)
    return SasTask(text, len(b.ops), len(b.names))


def _add_moves(
    b: _Builder, motions: list[Fact], cells_of: dict[str, list[str]], fast: bool = True
) -> None:
    """``move ?q1 ?q2 ?b ?t`` for each ``motion`` fact and each cell of ``q2``.

    Most of a cluttered task's operators are moves (2-3 thousand), so the fast
    path writes them directly: the text and the variable order are exactly what
    :meth:`_Builder.op` makes of pre [at_config q1, not just_moved] and eff
    [at_config q2, not at_config q1, just_moved] (``fast=False``, which
    tests/test_sas.py compares it with); half the builder's time on clutter tasks.
    """
    T, F = _TRUE, _FALSE
    move_cost = ACTION_COSTS["move"]
    at_var: dict[str, int] = {}  # q -> the variable at_config(q)
    vj = None
    for _, q1, q2, t in motions:
        cells = cells_of.get(q2)
        if not cells:
            continue
        if q1 == q2 or not fast:  # (no motion to itself is ever offered)
            for cell in cells:
                b.op(
                    "move",
                    (q1, q2, cell, t),
                    [(("at_config", q1), T), (("just_moved",), F)],
                    [(("at_config", q2), T), (("at_config", q1), F), (("just_moved",), T)],
                )
            continue
        v1 = at_var.get(q1)
        if v1 is None:
            v1 = at_var[q1] = b.var(("at_config", q1))
        if vj is None:
            vj = b.var(("just_moved",))
        v2 = at_var.get(q2)
        if v2 is None:
            v2 = at_var[q2] = b.var(("at_config", q2))
        body = f"\n0\n3\n0 {v2} -1 {T}\n0 {v1} {T} {F}\n0 {vj} {F} {T}\n{move_cost}\nend_operator"
        head = f"begin_operator\nmove {q1} {q2} "
        b.ops.extend(f"{head}{cell} {t}{body}" for cell in cells)


def _cells_blocking(by_pred: dict[str, list[Fact]]) -> dict[tuple[str, str], list[str]]:
    """(object, cell) -> the shadows the object would hide from there."""
    out: dict[tuple[str, str], list[str]] = {}
    for _, o, cell, r in by_pred.get("blocks_view_at", ()):
        out.setdefault((o, cell), []).append(r)
    return out
