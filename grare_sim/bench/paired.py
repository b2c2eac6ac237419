"""The paired-state protocol (``grare-sim bench --protocol paired-state``): every order decides from the same state.

Each cycle the loop observes once (render, detect, label) and every order scores that observation.
From the settled state, saved, each order picks its grasp by the loop's own rules
(:meth:`grare_sim.loop.PickLoop.attempt`: the collision filter, IK and planning, first candidate
that passes) and its pick is executed in physics; the state is restored bit for bit (the whole
``MjData``, the executor's clock and the episode's bookkeeping) before the next order's turn.
Orders that pick the same grasp share one execution: the second finds it already run from this
state and takes its result. Every order's outcome is recorded against the cycle.

The episode then goes on from the branch of one order, drawn uniformly from the orders with a
generator seeded by the run's seed, the scene and the episode (:data:`BRANCH_RULE`). The draw reads
no outcome and no order's place in ``--orders``: at every cycle each order's branch is as likely as
any other's, so the states visited favour no order. Following successes would favour easy states;
taking the orders' branches in turn would give the first-listed order the first branch of every
episode (and episodes end early).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from grare_sim.loop.pick_loop import PickLoop
from grare_sim.loop.episode import BRANCH_RULE, PAIRED
from grare_sim.planning.executor import PhysicsError

if TYPE_CHECKING:
    from grare_sim.bench.config import BenchConfig
    from grare_sim.loop.episode import Episode
    from grare_sim.bench.run import EpisodeTask

#: Appended to (seed, scene, episode) for the branch draw: a stream of its own, so that it never
#: shares draws with an order seeded from the same triple (the random order is).
BRANCH_STREAM = 0x6272616E


@dataclass
class CellState:
    """What decides the rest of an episode: the physics, the executor's clock and the episode's bookkeeping."""

    data: object  # a full MjData copy
    sim_time: float  # executor clock [s]: its timeouts compare differences of this running sum
    steps: int
    episode: Episode


def save(loop: PickLoop) -> CellState:
    """The loop's state now (copies: later steps leave it as it is)."""
    ex = loop.executor
    return CellState(copy.copy(loop.data), ex.sim_time, ex.steps, copy.deepcopy(loop.episode))


def restore_physics(loop: PickLoop, state: CellState) -> None:
    """Physics and the executor's clock as saved, bit for bit (every MjData field: contacts, warnings,
    sleep; the executor's views into the state stay valid: the copy goes into the same buffers)."""
    import mujoco

    mujoco.mj_copyData(loop.data, loop.model, state.data)
    loop.executor.sim_time, loop.executor.steps = state.sim_time, state.steps


def restore(loop: PickLoop, state: CellState) -> None:
    """The whole saved state (``state`` stays unchanged, to be restored again)."""
    restore_physics(loop, state)
    loop.episode = copy.deepcopy(state.episode)


@dataclass
class _Execution:
    leader: str  # the order whose pick ran in physics
    after: CellState  # the physics when it ended
    changes: dict  # record field -> ('add', delta) for counters, ('set', value) otherwise
    outcome: str | None
    error: PhysicsError | None
    motion: tuple  # (path, approach, lift) joint points [rad] it drove
    wall: float = 0.0  # s of wall clock the execution took (as its leader's record says)


def _changes(before, after) -> dict:
    """What an execution wrote into the attempt record: counters as differences (each order's own
    planning before the execution differs), everything else as values."""
    out = {}
    for f in fields(after):
        b, a = getattr(before, f.name), getattr(after, f.name)
        if f.name == "timings" or type(a) is float and type(b) is float and np.isnan(a) and np.isnan(b):
            continue
        if a == b:
            continue
        if type(a) is int and type(b) is int:
            out[f.name] = ("add", a - b)
        else:
            out[f.name] = ("set", copy.deepcopy(a))
    return out


def _same_motion(a: tuple, b: tuple) -> bool:
    """Whether two (path, approach, lift) motions have the same joint points, bit for bit."""
    return all(len(x) == len(y) and all(np.array_equal(p, q) for p, q in zip(x, y)) for x, y in zip(a, b))


def _apply(rec, changes: dict) -> None:
    for name, (how, v) in changes.items():
        setattr(rec, name, getattr(rec, name) + v if how == "add" else copy.deepcopy(v))


class BranchingLoop(PickLoop):
    """The closed loop with one change: a grasp already executed from the current saved state is
    not run again; its result (the physics when it ended, what it wrote into the record) is taken.

    Only the execution step (``PickLoop._execute``) is wrapped, so :meth:`PickLoop.attempt` stays
    the one place that says how a cycle picks and records its grasp. :meth:`decide` runs one
    order's cycle from a saved state; :attr:`executions` are the grasps run in physics since the
    last :meth:`new_state`. A decision that shares an execution carries its wall time
    (``timings['execute_wall']``, s).
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.executions: dict = {}  # executed slot -> _Execution, from the current saved state
        self._order = ""

    def new_state(self) -> None:
        self.executions = {}

    def decide(self, order: str, start: CellState, obs, scores, order_seconds: float):
        """One order's cycle from a saved state.

        Args:
            order: the order's name (names the execution it leads).
            start: the cycle's saved state, restored first.
            obs: the cycle's observation.
            scores: the order's score per candidate.
            order_seconds: wall time of the order's scoring [s].

        Returns:
            (its AttemptRecord, the state it leaves: its branch).
        """
        restore(self, start)
        self._order = order
        rec = self.attempt(obs, scores, order_seconds=order_seconds)
        ex = self.executions.get(rec.executed_slot)
        if ex is not None and ex.leader == order:
            ex.wall = rec.timings["execute_wall"]
        elif ex is not None:
            rec.timings["execute_wall"] = ex.wall  # the wall time of the execution it shares
        return rec, save(self)

    def _execute(self, path, line, lift, checker, planner, rec, width, tcp):
        done = self.executions.get(rec.executed_slot)
        if done is not None and not _same_motion(done.motion, (path, line, lift)):
            # planning is seeded per query, so this does not happen; if it did, sharing would be wrong
            raise RuntimeError(f"candidate {rec.executed_slot} was planned two ways from the same state "
                               f"(orders {done.leader} and {self._order}): the execution cannot be shared")
        if done is not None:  # the same grasp from the same state: the same execution
            restore_physics(self, done.after)
            _apply(rec, done.changes)
            if done.error is not None:
                raise PhysicsError(str(done.error))
            return done.outcome
        before = copy.deepcopy(rec)
        outcome, error = None, None
        try:
            outcome = super()._execute(path, line, lift, checker, planner, rec, width, tcp)
        except PhysicsError as exc:
            error = exc
        ex = self.executor
        self.executions[rec.executed_slot] = _Execution(
            self._order, CellState(copy.copy(self.data), ex.sim_time, ex.steps, None), _changes(before, rec),
            outcome, error, copy.deepcopy((path, line, lift)))
        if error is not None:
            raise error
        return outcome


def protocol_code() -> str:
    """Hash of this module: how states are saved, restored and shared, and the branch rule."""
    import hashlib
    from pathlib import Path

    return hashlib.sha1(Path(__file__).read_bytes()).hexdigest()[:12]


def branch_rng(seed: int, scene_index: int, episode: int) -> np.random.Generator:
    """The generator of one scene-episode's branch draws (:data:`BRANCH_RULE`)."""
    return np.random.default_rng([int(seed), int(scene_index), int(episode), BRANCH_STREAM])


def run_paired_episode(cfg: BenchConfig, task: EpisodeTask, out_dir: str | None = None) -> dict:
    """One scene-episode under the paired-state protocol, every order of ``cfg`` on the same states.

    Returns:
        ``{"key", "protocol", "episodes"}``: one record per order, keyed as that order's episode
        (``order/sN/eE``), whose ``attempts`` are its decisions, one per cycle (AttemptRecord fields,
        plus ``followed``: the order whose branch the episode went on from; ``execution``: the order
        whose execution an executed decision took, itself or one that picked the same grasp first;
        ``executions``: grasps run in physics that cycle). The accounting (objects placed, left,
        pushed out, end reason, cycles) is the followed branch's, the same in every order's record;
        ``wall_seconds`` is the whole scene-episode's [s], ``sim_seconds`` the followed branch's
        simulated time and ``sim_seconds_all`` every execution's [s].
    """
    from grare_sim.bench.worker import _WORKER_CACHE, _components, _detector_key, _order_key, scene_seed
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    t0 = time.perf_counter()
    _components(cfg)
    detector = _WORKER_CACHE[_detector_key(cfg)]
    policies = {o: _WORKER_CACHE[_order_key(cfg, o)] for o in cfg.orders}
    for p in policies.values():
        p.reset([cfg.seed, task.scene_index, task.episode])  # as each order's own episode would
    sseed = scene_seed(cfg.seed, task.scene_index, task.episode)
    scene = build_scene(recipe(cfg.suite, task.scene_index, sseed), robot=cfg.robot)
    loop = BranchingLoop(scene, detector, planner=cfg.planner, seed=sseed, depth_noise=cfg.depth_noise,
                         max_cycles=cfg.max_cycles, config=cfg.loop)
    draw = branch_rng(cfg.seed, task.scene_index, task.episode)
    decisions: dict[str, list[dict]] = {o: [] for o in cfg.orders}
    executions, sim_all = 0, 0.0
    while not loop.done:
        obs = loop.observe()
        start = save(loop)
        loop.new_state()
        recs, ends = {}, {}
        for o, policy in policies.items():
            t = time.perf_counter()
            scores = policy.score(obs.frame, obs.candidates, obs.labels_for(policy))
            order_s = time.perf_counter() - t
            rec, ends[o] = loop.decide(o, start, obs, scores, order_s)
            segment_s = getattr(policy, "timings", {}).get("segment")
            if segment_s is not None:
                rec.timings["segment"] = float(segment_s)
            recs[o] = rec
        followed = cfg.orders[int(draw.integers(len(cfg.orders)))]
        restore(loop, ends[followed])
        run = loop.executions
        executions += len(run)
        sim_all += sum(e.after.sim_time - start.sim_time for e in run.values())
        for o, rec in recs.items():
            leader = run[rec.executed_slot].leader if rec.executed_slot >= 0 else None
            decisions[o].append(dict(rec.to_dict(), protocol=PAIRED, followed=followed, execution=leader,
                                     executions=len(run)))
    summary = loop.summary()  # the followed branch's accounting
    loop.close()
    summary.pop("attempts")  # the followed decisions, in every order's attempts
    shared = {"protocol": PAIRED, "branch_rule": BRANCH_RULE, "orders": list(cfg.orders), "detector": cfg.detector,
              "scene": task.scene_index, "episode": task.episode, "scene_seed": sseed,
              "difficulty": scene.recipe.difficulty, "objects": list(scene.recipe.object_ids),
              "objects_total": scene.num_objects, **summary, "executions": executions,
              "wall_seconds": time.perf_counter() - t0, "sim_seconds": loop.executor.sim_time,
              "sim_seconds_all": sim_all}
    episodes = [dict(shared, key=f"{o}/s{task.scene_index}/e{task.episode}", order=o, attempts=decisions[o])
                for o in cfg.orders]
    return {"key": task.key, "protocol": PAIRED, "scene": task.scene_index, "episodes": episodes}
