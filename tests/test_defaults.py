"""Each default lives in one place: the bench's options, the env's arguments and the commands'
flags read the same constants, and no signature or flag writes one of them out again."""

import ast
import dataclasses
import inspect
from pathlib import Path

from grare_sim.bench.config import BenchConfig

PKG = Path(__file__).resolve().parents[1] / "grare_sim"
#: value -> the one module that may write it out as a default
HOMES = {"antipodal": "detectors/common.py", "paper10": "sim/suites.py", "rrtstar": "planning/motion.py",
         "own": "perception/__init__.py", "graspnet": "evaluate.py", "pad": "rerank/shards.py"}


def test_the_bench_flags_default_to_the_bench_config():
    from grare_sim.cli import build_parser

    args = build_parser().parse_args(["bench"])
    cfg = BenchConfig()
    for name in ("detector", "suite", "seed", "planner", "max_candidates", "lam", "masks", "max_cycles", "protocol"):
        assert getattr(args, name) == getattr(cfg, name), name
    assert args.loop == [] and args.loop_config is None  # the loop's defaults: LoopConfig's own


def test_the_env_defaults_to_the_bench_config():
    from grare_sim.gym_env.pick_env import GraRePickEnv

    params = inspect.signature(GraRePickEnv).parameters
    cfg = BenchConfig()
    for name in ("detector", "suite", "planner", "max_candidates", "depth_noise"):
        assert params[name].default == getattr(cfg, name), name


def _written_defaults(tree):
    """(line, value) of every literal string given as a function default or an argparse ``default=``."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for d in node.args.defaults + [d for d in node.args.kw_defaults if d is not None]:
                if isinstance(d, ast.Constant):
                    yield d.lineno, d.value
        elif isinstance(node, ast.Call):
            for kw in node.keywords:
                if kw.arg == "default" and isinstance(kw.value, ast.Constant):
                    yield kw.value.lineno, kw.value.value
        elif isinstance(node, ast.AnnAssign) and isinstance(node.value, ast.Constant):  # dataclass fields
            yield node.value.lineno, node.value.value


def test_no_default_is_written_out_twice():
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG).as_posix()
        for line, value in _written_defaults(ast.parse(path.read_text())):
            if isinstance(value, str) and value in HOMES and HOMES[value] != rel:
                bad.append(f"{rel}:{line} default {value!r} (its home: {HOMES[value]})")
    assert not bad, bad


def test_the_bench_config_fields_have_their_homes_defaults():
    from grare_sim.detectors.common import DEFAULT_DETECTOR, DEFAULT_MAX_CANDIDATES
    from grare_sim.perception import DEFAULT_MASKS
    from grare_sim.planning.motion import DEFAULT_PLANNER
    from grare_sim.sim.suites import DEFAULT_SUITE

    f = {x.name: x.default for x in dataclasses.fields(BenchConfig)}
    assert (f["detector"], f["suite"], f["planner"], f["max_candidates"], f["masks"]) == (
        DEFAULT_DETECTOR, DEFAULT_SUITE, DEFAULT_PLANNER, DEFAULT_MAX_CANDIDATES, DEFAULT_MASKS)
