"""Bench worker processes: they die with their parent, and a detector the workers cannot see is
reported before any episode runs."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path


def _children(pid: int) -> list:
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                ppid = int((p / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                out.append(int(p.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_workers_die_with_a_killed_parent(tmp_path):
    script = textwrap.dedent(f"""
        from grare_sim.bench.config import BenchConfig
        from grare_sim.bench.run import run_bench
        cfg = BenchConfig(suite="smoke", orders=("detector", "random"), max_cycles=3, max_candidates=100)
        run_bench(cfg, {str(tmp_path)!r}, workers=2, progress=False)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script])
    workers = []
    deadline = time.time() + 120
    while time.time() < deadline and len(workers) < 2:  # the pool's two spawned workers
        workers = [c for c in _children(parent.pid) if "multiprocessing" in
                   (Path("/proc") / str(c) / "cmdline").read_bytes().decode(errors="replace")]
        time.sleep(0.2)
    assert len(workers) >= 2, "pool workers did not start"
    time.sleep(2.0)  # inside their first episode
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    # a starved worker may take a while to be scheduled and die; an orphan without the death signal
    # would finish its episode and then wait on the pool's queue forever
    deadline = time.time() + 60
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.2)
    left = [w for w in workers if _alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, "workers outlived their parent"


def test_detector_registered_in_main_is_reported_before_work(tmp_path):
    script = tmp_path / "mine.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        from grare_sim.bench.config import BenchConfig
        from grare_sim.bench.run import run_bench
        from grare_sim.detectors import register
        from grare_sim.detectors.base import make_detector
        from grare_sim.errors import GrareSimError

        if __name__ == "__main__":
            register("mine", lambda **kw: make_detector("antipodal", **kw))
            cfg = BenchConfig(detector="mine", suite="smoke", orders=("detector",), max_cycles=1)
            try:
                run_bench(cfg, {str(tmp_path / 'run')!r}, workers=2, progress=False)
            except GrareSimError as exc:
                print("ERROR", exc)
                sys.exit(2)
    """))
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stderr[-2000:]
    line = [x for x in res.stdout.splitlines() if x.startswith("ERROR")][0]
    assert "unknown detector 'mine'" in line and "in a worker process" in line and "entry point" in line
    assert not (tmp_path / "run").exists()  # checked before the run directory is made
