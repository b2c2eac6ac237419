"""Closed-loop benchmark (issue #5): per-cycle medians of render, detect, order, filter, IK
and planning (with plans and retries per cycle), and simulated execution time against wall
time (real-time factor).

    python benchmarks/bench_loop.py [--suite paper10] [--scenes 1,5,9] [--order detector] [--cycles 6]

``--compare REV`` runs every attempt twice from the same start state, once with the
physics of git revision REV (its cell and robot MJCF, its executor) and once with this tree's,
alternating which goes first, and prints both real-time factors and their ratio measured in
the same process (the machine is shared: only ratios measured side by side mean anything):

    python benchmarks/bench_loop.py --compare af3143e --scenes 8,9,10 --order oracle

``--compare-transfer`` does the same with this tree's physics for both, the transfer and the way
back planned once with the grasp motion's planner (RRT*, six seeds of 40,000 checks) and once
with the loop's transfer planner (``LoopConfig.transfer_planner``: RRTConnect, its seeds and check
budget). Every mode also prints CPU-time ratios
(``time.process_time``), which a loaded machine distorts far less than wall time.
"""

import argparse
import contextlib
import dataclasses
import functools
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import grare_sim  # noqa: F401
import mujoco
from grare_sim.loop.config import DEFAULT_LOOP, LoopConfig
from grare_sim.loop.pick_loop import PickLoop
from grare_sim.bench.worker import scene_seed
from grare_sim.detectors.base import make_detector
from grare_sim.orders import make_order
from grare_sim.paths import ASSETS
from grare_sim.planning import motion
from grare_sim.sim import cell as cellmod
from grare_sim.sim import robot
from grare_sim.sim.scene import build_scene, scene_spec
from grare_sim.sim.suites import recipe

REPO = Path(__file__).resolve().parents[1]
COMPUTE_TARGET = 0.35  # s per cycle, median on paper10 (all ten scenes: --scenes 1,2,3,4,5,6,7,8,9,10)
EXECUTION_TARGET = 40.0  # x real time, median per executed attempt on hard scenes
STATE = mujoco.mjtState.mjSTATE_INTEGRATION

# planning done inside execution (transfer and return paths) is in execute_wall; timed apart
_PLAN_IN_EXECUTE = {"on": False, "seconds": 0.0, "cpu": 0.0, "execute_cpu": 0.0}


def _instrument_planning():
    plan, execute = motion.MotionPlanner.plan, PickLoop._execute

    @functools.wraps(plan)
    def timed_plan(self, *a, **k):
        t, c = time.perf_counter(), time.process_time()
        try:
            return plan(self, *a, **k)
        finally:
            if _PLAN_IN_EXECUTE["on"]:
                _PLAN_IN_EXECUTE["seconds"] += time.perf_counter() - t
                _PLAN_IN_EXECUTE["cpu"] += time.process_time() - c

    @functools.wraps(execute)
    def flagged_execute(self, *a, **k):
        _PLAN_IN_EXECUTE["on"] = True
        c = time.process_time()
        try:
            return execute(self, *a, **k)
        finally:
            _PLAN_IN_EXECUTE["on"] = False
            _PLAN_IN_EXECUTE["execute_cpu"] += time.process_time() - c

    motion.MotionPlanner.plan = timed_plan
    PickLoop._execute = flagged_execute


def _attempt(loop, obs, scores, **kw):
    _PLAN_IN_EXECUTE.update(seconds=0.0, cpu=0.0, execute_cpu=0.0)
    rec = loop.attempt(obs, scores, **kw)
    rec.timings["plan_in_execute"] = _PLAN_IN_EXECUTE["seconds"]
    rec.timings["plan_in_execute_cpu"] = _PLAN_IN_EXECUTE["cpu"]
    rec.timings["execute_cpu"] = _PLAN_IN_EXECUTE["execute_cpu"]
    return rec


def _git_show(rev: str, path: Path) -> str:
    rel = path.resolve().relative_to(REPO).as_posix()
    return subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:{rel}"], check=True, capture_output=True,
                          text=True).stdout


def _baseline_executor(rev: str):
    src = _git_show(rev, REPO / "grare_sim" / "planning" / "executor.py")
    spec = importlib.util.spec_from_loader(f"_executor_{rev}", loader=None)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    exec(compile(src, f"{rev}:grare_sim/planning/executor.py", "exec"), mod.__dict__)
    return mod.Executor


@contextlib.contextmanager
def _assets_at(rev: str):
    """cellmod / robot read the cell and robot MJCF of revision ``rev`` inside this block."""
    with tempfile.TemporaryDirectory() as tmp:
        saved = cellmod.CELL_XML, robot.UR3_XML, robot.GRIPPER_XML
        new = []
        for path in saved:
            out = Path(tmp) / path.relative_to(ASSETS)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(_git_show(rev, path))
            new.append(out)
        cellmod.CELL_XML, robot.UR3_XML, robot.GRIPPER_XML = new
        try:
            yield
        finally:
            cellmod.CELL_XML, robot.UR3_XML, robot.GRIPPER_XML = saved


def _baseline_scene(scene, rev: str):
    """The same settled scene, compiled from revision ``rev``'s cell and robot MJCF."""
    with _assets_at(rev):
        model = scene_spec(scene.assets).compile()
    if (model.nq, model.nv, model.ngeom, model.nu) != (scene.model.nq, scene.model.nv, scene.model.ngeom,
                                                      scene.model.nu):
        sys.exit(f"--compare {rev}: its model has another structure; compare physics options only")
    return dataclasses.replace(scene, model=model)


def _ratio(rec) -> float:
    return rec.timings["execute_sim"] / rec.timings["execute_wall"]


def _physics_ratio(rec) -> float:
    return rec.timings["execute_sim"] / max(1e-9, rec.timings["execute_wall"] - rec.timings["plan_in_execute"])


def _cpu_ratio(rec) -> float:
    return rec.timings["execute_sim"] / max(1e-9, rec.timings["execute_cpu"])


def compare_transfer(args, det, pol, scenes):
    """Every attempt from the same state with the transfer planned by RRT* (old) and by the loop's
    transfer planner (new), alternating which goes first."""
    new_planner = DEFAULT_LOOP.transfer_planner
    # old: the grasp motion's planner, six seeds, 40,000 checks
    old_cfg = LoopConfig(transfer_planner=args.planner, transfer_seeds=tuple(motion.SEEDS), transfer_check_budget=40000)
    pairs = []
    t_total = {"old": 0.0, "new": 0.0}
    for idx in scenes:
        scene = build_scene(recipe(args.suite, idx, scene_seed(args.seed, idx, 0)))
        new = PickLoop(scene, det, planner=args.planner, seed=0, max_cycles=args.cycles)
        old = PickLoop(scene, det, planner=args.planner, seed=0, max_cycles=args.cycles, config=old_cfg)
        state = np.empty(mujoco.mj_stateSize(new.model, STATE))
        while not new.done:
            obs = new.observe()
            scores = pol.score(obs.frame, obs.candidates, obs.labels_for(pol))
            mujoco.mj_getState(new.model, new.data, state, STATE)
            mujoco.mj_setState(old.model, old.data, state, STATE)
            mujoco.mj_forward(old.model, old.data)
            old.cycle, old.empty_streak = new.cycle, new.empty_streak
            old.executor.sim_time = new.executor.sim_time
            order = (old, new) if len(pairs) % 2 == 0 else (new, old)
            recs = {}
            for loop in order:
                c = time.process_time()
                recs[loop is new] = _attempt(loop, obs, scores)
                t_total["new" if loop is new else "old"] += time.process_time() - c
            r_old, r_new = recs[False], recs[True]
            if r_new.timings.get("execute_wall", 0) > 0 and r_old.timings.get("execute_wall", 0) > 0:
                pairs.append((idx, scene.recipe.difficulty, r_old, r_new))
        new.close()
        old.close()
    if not pairs:
        print("no attempt was executed")
        return
    print(f"{len(pairs)} attempts on {args.suite} scenes {args.scenes} ({args.detector}, {args.order}), each from "
          f"the same state with the transfer planned by {args.planner} (old) and by {new_planner} (new), alternating:")
    for name, f in (("execution, CPU (execute_sim / execute CPU time)", _cpu_ratio),
                    ("execution, wall (execute_sim / execute_wall)", _ratio)):
        old_x = np.array([f(o) for _, _, o, _ in pairs])
        new_x = np.array([f(n) for _, _, _, n in pairs])
        print(f"  {name}: median per attempt old {np.median(old_x):.1f}x, new {np.median(new_x):.1f}x real time; "
              f"median new/old {np.median(new_x / old_x):.2f} (min {np.min(new_x / old_x):.2f})")
    for diff in sorted({d for _, d, _, _ in pairs}):
        sub = [(o, n) for _, d, o, n in pairs if d == diff]
        print(f"    {diff:<7} {len(sub):3d} attempts: execution (CPU) old {np.median([_cpu_ratio(o) for o, _ in sub]):.1f}x, "
              f"new {np.median([_cpu_ratio(n) for _, n in sub]):.1f}x")
    po = np.array([o.timings["plan_in_execute_cpu"] for *_, o, _ in pairs])
    pn = np.array([n.timings["plan_in_execute_cpu"] for *_, n in pairs])
    print(f"  transfer + return planning CPU per attempt: old median {np.median(po):.2f} s (max {po.max():.1f}), "
          f"new median {np.median(pn):.2f} s (max {pn.max():.1f})")
    same = sum(o.outcome == n.outcome for _, _, o, n in pairs)
    print(f"  outcomes agree in {same}/{len(pairs)} attempts; success old {sum(o.outcome == 'success' for *_, o, _ in pairs)}"
          f", new {sum(n.outcome == 'success' for *_, n in pairs)}")
    for _, _, o, n in pairs:
        if o.outcome != n.outcome:
            print(f"    differs: cycle {n.cycle} slot {n.executed_slot}: old {o.outcome} {o.lost_at}, new {n.outcome} "
                  f"{n.lost_at} (label {n.label})")
    print(f"  whole attempts (IK, planning, execution): old {t_total['old']:.1f} s, new {t_total['new']:.1f} s CPU")


def compare(args, det, pol, scenes):
    """Every attempt from the same state with REV's physics and with this tree's, alternating."""
    OldExecutor = _baseline_executor(args.compare)
    pairs = []
    t_total = {"old": 0.0, "new": 0.0}
    for idx in scenes:
        scene = build_scene(recipe(args.suite, idx, scene_seed(args.seed, idx, 0)))
        new = PickLoop(scene, det, planner=args.planner, seed=0, max_cycles=args.cycles)
        old = PickLoop(_baseline_scene(scene, args.compare), det, planner=args.planner, seed=0,
                                   max_cycles=args.cycles)
        old.executor = OldExecutor(old.model, old.data, speed_scale=new.executor.speed_scale)
        old.executor.watch(old.static_geoms)
        state = np.empty(mujoco.mj_stateSize(new.model, STATE))
        while not new.done:
            obs = new.observe()
            scores = pol.score(obs.frame, obs.candidates, obs.labels_for(pol))
            mujoco.mj_getState(new.model, new.data, state, STATE)
            mujoco.mj_setState(old.model, old.data, state, STATE)
            mujoco.mj_forward(old.model, old.data)
            old.cycle, old.empty_streak = new.cycle, new.empty_streak
            order = (old, new) if len(pairs) % 2 == 0 else (new, old)
            recs = {}
            for loop in order:
                t = time.perf_counter()
                recs[loop is new] = _attempt(loop, obs, scores)
                t_total["new" if loop is new else "old"] += time.perf_counter() - t
            r_old, r_new = recs[False], recs[True]
            if r_new.timings.get("execute_wall", 0) > 0 and r_old.timings.get("execute_wall", 0) > 0:
                pairs.append((idx, scene.recipe.difficulty, r_old, r_new))
        new.close()
        old.close()
    if not pairs:
        print("no attempt was executed")
        return
    print(f"{len(pairs)} attempts on {args.suite} scenes {args.scenes} ({args.detector}, {args.order}), each "
          f"from the same state with the physics of {args.compare} (old) and of this tree (new), alternating:")
    rows = [("execution (execute_sim / execute_wall)", _ratio),
            ("physics only (minus transfer/return planning)", _physics_ratio)]
    for name, f in rows:
        old_x = np.array([f(o) for _, _, o, _ in pairs])
        new_x = np.array([f(n) for _, _, _, n in pairs])
        print(f"  {name}: median per attempt old {np.median(old_x):.1f}x, new {np.median(new_x):.1f}x real time; "
              f"median new/old ratio {np.median(new_x / old_x):.2f} (min {np.min(new_x / old_x):.2f})")
    for diff in sorted({d for _, d, _, _ in pairs}):
        sub = [(o, n) for _, d, o, n in pairs if d == diff]
        print(f"    {diff:<7} {len(sub):3d} attempts: execution old {np.median([_ratio(o) for o, _ in sub]):.1f}x, "
              f"new {np.median([_ratio(n) for _, n in sub]):.1f}x")
    same = sum(o.outcome == n.outcome for _, _, o, n in pairs)
    print(f"  outcomes agree in {same}/{len(pairs)} attempts; success old {sum(o.outcome == 'success' for *_, o, _ in pairs)}"
          f", new {sum(n.outcome == 'success' for *_, n in pairs)}")
    for _, _, o, n in pairs:
        if o.outcome != n.outcome:
            print(f"    differs: cycle {n.cycle} slot {n.executed_slot}: old {o.outcome} {o.lost_at}, new {n.outcome} "
                  f"{n.lost_at} (label {n.label})")
    print(f"  whole attempts (IK, planning, execution): old {t_total['old']:.1f} s, new {t_total['new']:.1f} s wall")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="paper10")
    ap.add_argument("--scenes", default="1,5,9")
    ap.add_argument("--seed", type=int, default=0, help="bench seed: scene seeds as grare-sim bench's episode 0")
    ap.add_argument("--order", default="detector")
    ap.add_argument("--detector", default="antipodal")
    ap.add_argument("--planner", default="rrtstar")
    ap.add_argument("--cycles", type=int, default=6, help="cycles per scene")
    ap.add_argument("--compare", default=None, metavar="REV",
                    help="also run each attempt with the physics of git revision REV and print both")
    ap.add_argument("--compare-transfer", action="store_true",
                    help="run each attempt with the transfer planned by --planner and by the loop's transfer planner")
    args = ap.parse_args()
    det = make_detector(args.detector)
    pol = make_order(args.order, detector=args.detector)
    scenes = [int(x) for x in args.scenes.split(",")]
    _instrument_planning()
    if args.compare:
        compare(args, det, pol, scenes)
        return
    if args.compare_transfer:
        compare_transfer(args, det, pol, scenes)
        return
    rows = []
    for idx in scenes:
        scene = build_scene(recipe(args.suite, idx, scene_seed(args.seed, idx, 0)))
        loop = PickLoop(scene, det, planner=args.planner, seed=0, max_cycles=args.cycles)
        while not loop.done:
            obs = loop.observe()
            t = time.perf_counter()
            s = pol.score(obs.frame, obs.candidates, obs.labels_for(pol))
            rec = _attempt(loop, obs, s, order_seconds=time.perf_counter() - t)
            tm = rec.timings
            compute = sum(tm.get(k, 0.0) for k in ("render", "detect", "order", "filter", "ik", "plan"))
            rows.append({**{k: tm.get(k, 0.0) for k in ("render", "detect", "label", "order", "filter", "ik",
                                                       "plan", "execute_wall", "execute_sim", "plan_in_execute",
                                                       "plan_in_execute_cpu", "execute_cpu")},
                         "compute": compute, "plans": rec.plans, "retries": rec.retries,
                         "difficulty": scene.recipe.difficulty})
        loop.close()
    print(f"{len(rows)} cycles on {args.suite} scenes {args.scenes} ({args.detector}, {args.order}, "
          f"{args.planner}); medians per cycle:")
    for k in ("render", "detect", "order", "filter", "ik", "plan", "compute"):
        print(f"  {k:<14} {np.median([r[k] for r in rows]) * 1e3:8.1f} ms")
    labelled = [r["label"] for r in rows if r["label"] > 0]
    if labelled:
        print(f"  label          {np.median(labelled) * 1e3:8.1f} ms (privileged, per labelled cycle: the executed "
              f"candidate, or every candidate for a privileged order)")
    print(f"  plans/cycle    {np.median([r['plans'] for r in rows]):8.1f}   retries/cycle "
          f"{np.mean([r['retries'] for r in rows]):.2f} (mean)")
    exe = [r for r in rows if r["execute_wall"] > 0]
    if exe:
        sim = np.array([r["execute_sim"] for r in exe])
        wall = np.array([r["execute_wall"] for r in exe])
        phys = np.maximum(1e-9, wall - np.array([r["plan_in_execute"] for r in exe]))
        cpu = np.maximum(1e-9, np.array([r["execute_cpu"] for r in exe]))
        print(f"  execution      {np.median(sim):.2f} s simulated in {np.median(wall):.2f} s wall: "
              f"{np.median(sim / wall):.1f}x real time (physics alone {np.median(sim / phys):.1f}x); "
              f"CPU time {np.median(sim / cpu):.1f}x")
        print(f"  transfer + return planning: median {np.median([r['plan_in_execute_cpu'] for r in exe]):.2f} s CPU "
              f"per attempt (max {max(r['plan_in_execute_cpu'] for r in exe):.1f})")
        for diff in sorted({r["difficulty"] for r in exe}):
            sub = [r for r in exe if r["difficulty"] == diff]
            print(f"    {diff:<12} {np.median([r['execute_sim'] / r['execute_wall'] for r in sub]):.1f}x "
                  f"({len(sub)} attempts)")
    compute = np.median([r["compute"] for r in rows])
    print(f"compute per cycle (everything but execution and the privileged labels): median {compute * 1e3:.0f} ms, "
          f"target <= {COMPUTE_TARGET * 1e3:.0f} ms: {'ok' if compute <= COMPUTE_TARGET else 'MISSED'}")
    hard = [r["execute_sim"] / r["execute_wall"] for r in exe if r["difficulty"] == "hard"]
    if hard:
        print(f"execution on hard scenes: median {np.median(hard):.1f}x real time per attempt, target >= "
              f"{EXECUTION_TARGET:.0f}x: {'ok' if np.median(hard) >= EXECUTION_TARGET else 'MISSED'}")


if __name__ == "__main__":
    main()
