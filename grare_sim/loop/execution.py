"""Execution in physics: the guarded approach, closing, the lift, and the ways back.

:func:`grasp_and_lift` is the grasp itself, shared by the closed loop and ``grare-sim probe``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig


class Hand:
    """Which geoms are the fingers, and what the jaws hold.

    Fingertips may brush the floor (the labels allow it), the rest of the robot must clear the cell;
    each colliding geom on a finger body (pad or finger box) maps to its finger.
    """

    def __init__(self, model, spec):
        m = model
        self.spec = spec
        self.finger_bodies = [int(m.geom_bodyid[m.geom(n).id]) for n in spec.pad_geoms]
        self.finger_of = {g: int(m.geom_bodyid[g]) for g in range(m.ngeom)
                          if m.geom_bodyid[g] in self.finger_bodies and m.geom_contype[g]}
        self.tcp_site = m.site(spec.tcp_site).id

    def held_object(self, data, geom_to_object: dict) -> int:
        """Object touched by every finger, pads or finger bodies (-1 if none): what the jaws hold,
        whichever part of them holds it."""
        n = data.ncon
        touch: dict = {}
        for a, b in zip(data.contact.geom1[:n], data.contact.geom2[:n]):
            for g, other in ((a, b), (b, a)):
                if g in self.finger_of and other in geom_to_object:
                    touch.setdefault(geom_to_object[other], set()).add(self.finger_of[g])
        both = [o for o, fingers in touch.items() if len(fingers) == len(self.finger_bodies)]
        return both[0] if both else -1


@dataclass
class GraspResult:
    """``outcome``: 'lifted', 'collision_approach', 'empty_grasp' or 'slip' (lost during the lift)."""

    outcome: str
    gap: float = float("nan")  # jaw gap after closing [m] (nan: not closed)
    object: int = -1  # object grasped (-1: none; kept for a slip during the lift)
    short: float = 0.0  # m the guarded approach stopped short of the grasp pose


def grasp_and_lift(ex, hand: Hand, geom_to_object: dict, line, lift, width: float, tcp: np.ndarray,
                   path=None, config: LoopConfig = DEFAULT_LOOP) -> GraspResult:
    """Pre-shape the jaws to ``width`` (plus a margin, as the labels assume), drive ``path`` (to the
    pre-grasp pose, if given), approach along ``line`` guarded (``config.guard_force``), close at
    ``config.close_speed``, and lift along ``lift``.

    Nothing is undone on failure: the caller retreats or goes home.
    """
    ex.open_gripper(min(hand.spec.gripper.max_width, width + hand.spec.gripper.preshape_margin))
    if path is not None:
        ex.move_path(path[1:])
    # a guarded approach: it halts where the robot first presses on the cell (fingertips on the
    # floor); close enough to the grasp pose it closes there, otherwise the approach collided
    res = ex.move_polyline(line, stop_force=config.guard_force)
    short = float(np.linalg.norm(ex.data.site_xpos[hand.tcp_site] - tcp)) if res.stopped else 0.0
    if short > hand.spec.gripper.guard_slack or (not res.stopped and res.watched_force > config.approach_force_limit):
        return GraspResult("collision_approach", short=short)
    gap = ex.close_gripper(speed=config.close_speed)
    obj = hand.held_object(ex.data, geom_to_object)
    if gap < hand.spec.gripper.empty_gap or obj < 0:
        return GraspResult("empty_grasp", gap=gap, short=short)
    ex.move_polyline(lift)
    if hand.held_object(ex.data, geom_to_object) != obj:
        return GraspResult("slip", gap=gap, object=obj, short=short)
    return GraspResult("lifted", gap=gap, object=obj, short=short)


def retreat(ex, line, q_observe) -> None:
    """Open, back out along the approach, and return to the observation pose."""
    ex.open_gripper()
    ex.move_polyline(line[::-1][1:] + [line[0]] if len(line) > 1 else line)
    ex.move_path([q_observe])


def return_home(ex, checker, planner, q_observe) -> None:
    """Plan back to the observation pose in the current scene (a straight joint move if that fails)."""
    checker.sync(ex.data)
    plan = planner.plan(ex.q, q_observe)
    ex.move_path(plan.path[1:] if plan.success else [q_observe])


def transfer_planner(planner, config: LoopConfig = DEFAULT_LOOP):
    """The planner for the transfer with the held object and the way back (a failed one falls back
    to a straight joint move): ``config.transfer_planner`` with its seeds and check budget on
    ``planner``'s checker, at its resolution (``planner`` itself if it already is that planner)."""
    from grare_sim.planning.motion import MotionPlanner

    c = config
    seeds = tuple(c.transfer_seeds)
    if (planner.planner, planner.seeds, planner.check_budget) == (c.transfer_planner, seeds, c.transfer_check_budget):
        return planner
    return MotionPlanner(planner.checker, c.transfer_planner, time_limit=planner.time_limit,
                         resolution=planner.resolution, check_budget=c.transfer_check_budget, seeds=seeds)
