"""The Boxel TAMP domain (thesis Listing A.1) in unified-planning's Python API.

Same predicate and action names and meaning as the thesis: ``sense``, ``move``,
``pick``, ``place``, ``stack``; ``obj_at_boxel`` with its Know-If fluent
``obj_at_boxel_KIF``; static ``blocks_view_at``; stacking ``on``, ``on_table``,
``clear``, ``is_tray``; stack costs 2, every other action 1.

Differences, each for a reason:

* Typed: the thesis's category predicates ``Boxel``, ``Obj``, ``Config``,
  ``Grasp``, ``Trajectory`` are user types (``Obj`` is a subtype of ``Boxel``
  because a stacked object's boxel is the object itself). Typed parameters
  keep Fast Downward's grounding small.
* UP 1.3 cannot express ``:derived`` predicates, so ``blocks_view``,
  ``view_blocked`` and ``view_clear`` are expanded where they are used:
  ``view_clear(r)`` = ``is_shadow(r)`` and no object ``o`` is at a boxel ``b``
  with ``blocks_view_at(o, b, r)``; FD compiles the quantifier into axioms.
  :func:`derived_view_clear` evaluates the thesis's derived semantics in
  Python; tests check both agree.
* ``sense ?o ?r`` also needs ``not obj_pose_known(?o)``: without it the
  optimistic effect would let the planner "find" a visible object in a shadow.
* ``sense`` also needs ``handempty``: an object in the hand is lifted into
  the camera's sightlines (and no longer at a boxel, so the model thought the
  view clear). Plans of the form pick occluder, sense, place saw the view
  blocked by the held occluder in 41 of 46 blocked looks on
  find-and-tray-stack at 5 occluders (16 seeds), a replan each.
* ``place`` refuses a boxel from which the held object would block the view of
  a shadow some still-hidden object may occupy (``protect_unknown_views``).
* ``grasp_blocked_by(o, b, x, c)`` (static, from the geometry: every grasp
  of ``o`` at its cell ``b`` sweeps its fingers into ``x`` at ``c``): ``pick
  o b`` needs ``x`` gone from ``c`` first. Without it the planner learns
  "occluder in the fingers' way" one failed motion at a time and can spend
  seconds proposing the same blocked pick with fresh samples.
* ``look ?o ?r ?q`` (beyond the thesis, which leaves a hand camera as future
  work): the wrist camera at view configuration ``q`` looks into shadow
  ``r``, with ``sense``'s optimistic effects, cost 1. Its gates are named as
  the thesis names its stream facts: ``view_config(q, r)`` (static, from the
  ``sample-view`` stream: q's camera aims into r, in range, past the known
  objects) and ``view_clear_from(q, r)`` (from ``test-view-clear``, in the
  plan state that uses it: no object where the plan put it is on the
  sightlines). A move to ``q`` and the look cost 2, uncovering the view for
  ``sense`` at least 5, so the planner looks when it can. Built without a
  fixed camera (``fixed_camera=False``) the domain has no ``sense``; built
  without a hand camera (``hand_camera=False``, as the planner does for the
  thesis's fixed camera alone) it has no ``look``.
* ``just_moved`` (bookkeeping): no two moves in a row. A detour through a
  configuration no action uses is never needed, and without the rule the
  planner routes around a failed motion through unused configurations,
  multiplying stream evaluations.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import unified_planning.model as upm
from unified_planning.environment import Environment
from unified_planning.model import InstantaneousAction, Variable

__all__ = ["BoxelDomain", "ACTION_COSTS", "derived_blocks_view", "derived_view_clear"]

ACTION_COSTS = {"sense": 1, "look": 1, "move": 1, "pick": 1, "place": 1, "stack": 2}

# name -> parameter type names; the fluents of Listing A.1 (derived ones excluded)
_FLUENTS: dict[str, tuple[str, ...]] = {
    "is_shadow": ("Boxel",),
    "is_object": ("Boxel",),
    "is_free_space": ("Boxel",),
    "blocks_view_at": ("Obj", "Boxel", "Boxel"),
    "obj_at_boxel": ("Obj", "Boxel"),
    "obj_at_boxel_KIF": ("Obj", "Boxel"),
    "at_config": ("Config",),
    "handempty": (),
    "holding": ("Obj",),
    "obj_pose_known": ("Obj",),
    "valid_grasp": ("Obj", "Grasp"),
    "motion": ("Config", "Config", "Trajectory"),
    "kin_solution": ("Obj", "Boxel", "Grasp", "Config"),
    "config_for_boxel": ("Config", "Boxel"),
    "boxel_fits": ("Obj", "Boxel"),
    "on_surface": ("Boxel",),
    "on": ("Obj", "Obj"),
    "on_table": ("Obj",),
    "clear": ("Obj",),
    "is_tray": ("Obj",),
    "just_moved": (),
    "stack_kin": ("Obj", "Obj", "Grasp", "Config"),
    "grasp_blocked_by": ("Obj", "Boxel", "Obj", "Boxel"),
    "view_config": ("Config", "Boxel"),
    "view_clear_from": ("Config", "Boxel"),
}


@dataclass(frozen=True)
class BoxelDomain:
    """Types, fluents and actions of the domain, built in one UP environment.

    Build with :meth:`build`; add to a problem with :meth:`install`.

    Attributes:
        env: the unified-planning environment every expression lives in.
        types: type name -> UP type (``Boxel``, ``Obj``, ``Config``, ``Grasp``,
            ``Trajectory``).
        fluents: fluent name -> UP fluent.
        actions: action name -> UP action.
        protect_unknown_views: whether ``place`` refuses view-blocking cells.
        fixed_camera: whether there is a fixed camera to ``sense`` with
            (without one the domain has no ``sense``; ``look`` remains).
    """

    env: Environment
    types: dict
    fluents: dict
    actions: dict
    protect_unknown_views: bool
    fixed_camera: bool = True
    hand_camera: bool = True

    @classmethod
    def build(
        cls,
        env: Environment,
        protect_unknown_views: bool = True,
        fixed_camera: bool = True,
        hand_camera: bool = True,
    ) -> BoxelDomain:
        tm = env.type_manager
        boxel = tm.UserType("Boxel")
        types = {
            "Boxel": boxel,
            "Obj": tm.UserType("Obj", boxel),
            "Config": tm.UserType("Config"),
            "Grasp": tm.UserType("Grasp"),
            "Trajectory": tm.UserType("Trajectory"),
        }
        fluents = {
            name: upm.Fluent(
                name,
                tm.BoolType(),
                [upm.Parameter(f"p{i}", types[t], env) for i, t in enumerate(sig)],
                env,
            )
            for name, sig in _FLUENTS.items()
        }
        dom = cls(env, types, fluents, {}, protect_unknown_views, fixed_camera, hand_camera)
        makers = ((dom._sense,) if fixed_camera else ()) + ((dom._look,) if hand_camera else ())
        for make in (*makers, dom._move, dom._pick, dom._place, dom._stack):
            action = make()
            dom.actions[action.name] = action
        return dom

    def install(self, problem: upm.Problem) -> None:
        """Add the fluents (default False) and actions to ``problem``."""
        false = self.env.expression_manager.FALSE()
        for f in self.fluents.values():
            problem.add_fluent(f, default_initial_value=false)
        for a in self.actions.values():
            problem.add_action(a)

    # --- visibility (expanded derived predicates) ----------------------------------

    def blocks_view(self, obj, region):
        """``blocks_view(obj, region)``: obj is now at a boxel from which it blocks region."""
        f, em = self.fluents, self.env.expression_manager
        b = Variable("bv_b", self.types["Boxel"], self.env)
        return em.Exists(em.And(f["obj_at_boxel"](obj, b), f["blocks_view_at"](obj, b, region)), b)

    def view_clear(self, region):
        """``view_clear(region)``: a shadow that no object currently blocks."""
        em = self.env.expression_manager
        o = Variable("vc_o", self.types["Obj"], self.env)
        return em.And(
            self.fluents["is_shadow"](region), em.Forall(em.Not(self.blocks_view(o, region)), o)
        )

    # --- actions ------------------------------------------------------------------

    def _action(self, name: str, **params) -> InstantaneousAction:
        types = {k: self.types[v] for k, v in params.items()}
        return InstantaneousAction(name, _env=self.env, **types)

    def _sense(self) -> InstantaneousAction:
        f = self.fluents
        a = self._action("sense", o="Obj", region="Boxel")
        o, r = a.parameter("o"), a.parameter("region")
        a.add_precondition(self.view_clear(r))
        em = self.env.expression_manager
        a.add_precondition(em.Not(f["obj_at_boxel_KIF"](o, r)))
        a.add_precondition(em.Not(f["obj_pose_known"](o)))
        a.add_precondition(f["handempty"]())
        a.add_effect(f["obj_at_boxel_KIF"](o, r), True)
        a.add_effect(f["obj_at_boxel"](o, r), True)  # optimistic: assume found
        a.add_effect(f["obj_pose_known"](o), True)
        return a

    def _look(self) -> InstantaneousAction:
        """``look ?o ?r ?q``: the hand camera at view configuration ``q`` looks into ``r``.

        ``view_config(q, r)`` (static, from the view stream): q's camera aims
        into r, in range; ``view_clear_from(q, r)`` (certified where the plan
        uses it): no object where the plan has put them is in the camera's
        sightlines into r. The hand is empty, as for ``sense``.
        """
        f = self.fluents
        em = self.env.expression_manager
        a = self._action("look", o="Obj", region="Boxel", q="Config")
        o, r, q = a.parameter("o"), a.parameter("region"), a.parameter("q")
        for pre in (
            f["is_shadow"](r),
            f["at_config"](q),
            f["view_config"](q, r),
            f["view_clear_from"](q, r),
            em.Not(f["obj_at_boxel_KIF"](o, r)),
            em.Not(f["obj_pose_known"](o)),
            f["handempty"](),
        ):
            a.add_precondition(pre)
        a.add_effect(f["obj_at_boxel_KIF"](o, r), True)
        a.add_effect(f["obj_at_boxel"](o, r), True)  # optimistic: assume found
        a.add_effect(f["obj_pose_known"](o), True)
        a.add_effect(f["just_moved"](), False)
        return a

    def _move(self) -> InstantaneousAction:
        f = self.fluents
        a = self._action("move", q1="Config", q2="Config", b="Boxel", t="Trajectory")
        q1, q2, b, t = (a.parameter(n) for n in ("q1", "q2", "b", "t"))
        a.add_precondition(f["at_config"](q1))
        a.add_precondition(f["config_for_boxel"](q2, b))
        a.add_precondition(f["motion"](q1, q2, t))
        a.add_precondition(self.env.expression_manager.Not(f["just_moved"]()))
        a.add_effect(f["at_config"](q2), True)
        a.add_effect(f["at_config"](q1), False)
        a.add_effect(f["just_moved"](), True)
        return a

    def _pick(self) -> InstantaneousAction:
        f = self.fluents
        a = self._action("pick", o="Obj", b="Boxel", g="Grasp", q="Config")
        o, b, g, q = (a.parameter(n) for n in ("o", "b", "g", "q"))
        for pre in (
            f["handempty"](),
            f["at_config"](q),
            f["clear"](o),
            f["obj_at_boxel_KIF"](o, b),
            f["obj_at_boxel"](o, b),
            f["kin_solution"](o, b, g, q),
        ):
            a.add_precondition(pre)
        em = self.env.expression_manager
        x, c = (
            Variable("gb_x", self.types["Obj"], self.env),
            Variable("gb_c", self.types["Boxel"], self.env),
        )
        blocked = em.And(f["grasp_blocked_by"](o, b, x, c), f["obj_at_boxel"](x, c))
        a.add_precondition(em.Forall(em.Not(blocked), x, c))
        a.add_effect(f["holding"](o), True)
        a.add_effect(f["handempty"](), False)
        a.add_effect(f["just_moved"](), False)
        a.add_effect(f["obj_at_boxel"](o, b), False)
        a.add_effect(f["on_table"](o), False)
        x = Variable("x", self.types["Obj"], self.env)
        # picking ?o off a support ?x makes ?x clear again
        a.add_effect(f["on"](o, x), False, f["on"](o, x), forall=[x])
        a.add_effect(f["clear"](x), True, f["on"](o, x), forall=[x])
        return a

    def _place(self) -> InstantaneousAction:
        f = self.fluents
        a = self._action("place", o="Obj", b="Boxel", g="Grasp", q="Config")
        o, b, g, q = (a.parameter(n) for n in ("o", "b", "g", "q"))
        for pre in (
            f["holding"](o),
            f["at_config"](q),
            f["is_free_space"](b),
            f["on_surface"](b),
            f["boxel_fits"](o, b),
            f["kin_solution"](o, b, g, q),
        ):
            a.add_precondition(pre)
        if self.protect_unknown_views:
            a.add_precondition(self._keeps_unknown_views(o, b))
        a.add_effect(f["handempty"](), True)
        a.add_effect(f["just_moved"](), False)
        a.add_effect(f["obj_at_boxel"](o, b), True)
        a.add_effect(f["obj_at_boxel_KIF"](o, b), True)
        a.add_effect(f["on_table"](o), True)
        a.add_effect(f["holding"](o), False)
        a.add_effect(f["is_free_space"](b), False)
        return a

    def _keeps_unknown_views(self, o, b):
        """No shadow blocked from ``b`` may still hide an object whose pose is unknown."""
        f, em = self.fluents, self.env.expression_manager
        r = Variable("pv_r", self.types["Boxel"], self.env)
        h = Variable("pv_h", self.types["Obj"], self.env)
        unknown_for_h = em.And(em.Not(f["obj_pose_known"](h)), em.Not(f["obj_at_boxel_KIF"](h, r)))
        return em.Forall(em.Implies(f["blocks_view_at"](o, b, r), em.Not(unknown_for_h)), r, h)

    def _stack(self) -> InstantaneousAction:
        f = self.fluents
        a = self._action("stack", o="Obj", on_obj="Obj", g="Grasp", q="Config")
        o, s, g, q = (a.parameter(n) for n in ("o", "on_obj", "g", "q"))
        for pre in (
            f["holding"](o),
            f["at_config"](q),
            f["clear"](s),
            f["stack_kin"](o, s, g, q),
        ):
            a.add_precondition(pre)
        a.add_effect(f["handempty"](), True)
        a.add_effect(f["just_moved"](), False)
        a.add_effect(f["on"](o, s), True)
        a.add_effect(f["clear"](o), True)
        a.add_effect(f["obj_at_boxel"](o, o), True)  # a stacked object's boxel is itself
        a.add_effect(f["obj_at_boxel_KIF"](o, o), True)
        a.add_effect(f["holding"](o), False)
        a.add_effect(f["clear"](s), False)
        return a

    def precondition_atoms(self, action: str) -> list[tuple[str, tuple[str, ...]]]:
        """Positive atomic preconditions of ``action`` as (fluent, parameter names)."""
        out = []
        for pre in self.actions[action].preconditions:
            if pre.is_fluent_exp() and all(a.is_parameter_exp() for a in pre.args):
                out.append((pre.fluent().name, tuple(a.parameter().name for a in pre.args)))
        return out

    def parameter_names(self, action: str) -> tuple[str, ...]:
        return tuple(p.name for p in self.actions[action].parameters)

    def costs(self) -> dict:
        """Action -> UP integer constant cost, for ``MinimizeActionCosts``."""
        em = self.env.expression_manager
        return {a: em.Int(ACTION_COSTS[name]) for name, a in self.actions.items()}


# --- the thesis's derived semantics, evaluated directly ------------------------------


def derived_blocks_view(
    obj: str, region: str, at: Iterable[tuple[str, str]], blocks: set[tuple[str, str, str]]
) -> bool:
    """Derived ``blocks_view``: some ``obj_at_boxel(obj, b)`` with ``blocks_view_at(obj, b, region)``."""
    return any(o == obj and (o, b, region) in blocks for o, b in at)


def derived_view_clear(
    region: str,
    shadows: set[str],
    objects: Iterable[str],
    at: Iterable[tuple[str, str]],
    blocks: set[tuple[str, str, str]],
) -> bool:
    """Derived ``view_clear`` (stratified negation): a shadow with no ``view_blocked``."""
    at = list(at)
    view_blocked = any(derived_blocks_view(o, region, at, blocks) for o in objects)
    return region in shadows and not view_blocked
