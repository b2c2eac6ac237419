"""The planner's state-validity check (:meth:`CollisionChecker.valid`): microseconds per check on a
hard paper10 pile, in the four situations the loop plans in (free arm; an object held and carried;
start contacts ignored; both), optionally against git revision REV's checker in the same process
(alternating blocks; CPU time, so a loaded machine distorts the ratio less than the times).

    python benchmarks/bench_collision_check.py [--scene 9] [--states 2000] [--compare REV]

Every check of the planning runs through this function (transfers and the way back spend most of
their time in it), so its cost scales the loop's planning time. With ``--compare`` the two
checkers' answers must agree on every state, or the script exits 1.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MODES = ("free", "held", "start contacts", "held + start contacts")


def _old_checker(rev: str):
    """CollisionChecker class of ``rev``'s grare_sim/planning/motion.py (imported under another name)."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:grare_sim/planning/motion.py"],
                         capture_output=True, text=True, check=True).stdout
    path = Path(tempfile.mkdtemp()) / "old_motion.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("old_motion", path)
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules["old_motion"] = mod
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod.CollisionChecker


def _checker(cls, scene, data, mode: str):
    ch = cls(scene.model, data, margin=0.01)
    if "start contacts" in mode:  # the worst case: every robot-object pair ignored
        obj, rob = np.flatnonzero(ch.object_geoms), np.flatnonzero(ch.robot_geoms)
        ch.allowed = {(min(int(a), int(b)), max(int(a), int(b))) for a in rob for b in obj}
    if "held" in mode:
        ch.attach(int(scene.body_ids[0]))
    return ch


def _cpu(ch, states) -> float:
    t = time.process_time()
    for q in states:
        ch.valid(q)
    return time.process_time() - t


def main(argv=None) -> int:
    from grare_sim.bench.worker import scene_seed
    from grare_sim.planning.motion import CollisionChecker
    from grare_sim.robots import UR3_2F85
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=int, default=9, help="paper10 scene (default 9, a hard pile)")
    ap.add_argument("--states", type=int, default=2000, help="arm states per block (default 2000)")
    ap.add_argument("--blocks", type=int, default=6, help="timed blocks per checker (default 6)")
    ap.add_argument("--compare", default=None, metavar="REV", help="also time REV's checker, alternating")
    args = ap.parse_args(argv)

    scene = build_scene(recipe("paper10", args.scene, scene_seed(0, args.scene, 0)))
    data = scene.make_data()
    rng = np.random.default_rng(0)
    # states around the observation pose: over the pile, where planning spends its checks
    states = [UR3_2F85.observe_q + rng.normal(0.0, 0.6, 6) for _ in range(args.states)]
    old = _old_checker(args.compare) if args.compare else None
    print(f"paper10 scene {args.scene}: {len(states)} arm states per block, {args.blocks} blocks, CPU time")
    agree = True
    for mode in MODES:
        new_ch = _checker(CollisionChecker, scene, data, mode)
        if old is None:
            t = sum(_cpu(new_ch, states) for _ in range(args.blocks))
            print(f"  {mode:<22} {t / (args.blocks * len(states)) * 1e6:7.1f} us per check")
            continue
        old_ch = _checker(old, scene, data, mode)
        t_old = t_new = 0.0
        for b in range(args.blocks):
            for ch in ((old_ch, new_ch) if b % 2 == 0 else (new_ch, old_ch)):
                dt = _cpu(ch, states)
                if ch is old_ch:
                    t_old += dt
                else:
                    t_new += dt
        same = [old_ch.valid(q) for q in states] == [new_ch.valid(q) for q in states]
        agree &= same
        n = args.blocks * len(states)
        print(f"  {mode:<22} {args.compare} {t_old / n * 1e6:7.1f} us, this tree {t_new / n * 1e6:7.1f} us per "
              f"check: ratio {t_new / t_old:.2f}; answers {'equal' if same else 'DIFFER'}")
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main())
