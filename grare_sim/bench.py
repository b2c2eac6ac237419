"""``grare-sim bench``: the paper's closed-loop protocol, paired across orders, resumable.

Every order runs on the same scenes from the same seeds; only the order
changes. Results live in ``runs/NAME/``: ``config.json`` (the snapshot a
resumed run must match), ``attempts.jsonl`` and ``episodes.jsonl``
(append-only; an episode's line is written after its attempts and marks it
finished), and ``summary.json``. A run killed at any point loses at most the
episodes in flight.
"""

from __future__ import annotations

import json
import os
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

import grare_sim
from grare_sim.errors import ConfigError

CONFIG_FILE, ATTEMPTS_FILE, EPISODES_FILE, SUMMARY_FILE = "config.json", "attempts.jsonl", "episodes.jsonl", \
    "summary.json"


@dataclass(frozen=True, kw_only=True)
class BenchConfig:
    detector: str = "antipodal"
    suite: str = "paper10"
    orders: tuple = ("detector", "grare")
    seed: int = 0
    episodes_per_scene: int = 1
    scenes: tuple = ()  # 1-based indices; empty = all scenes of the suite
    planner: str = "rrtstar"
    depth_noise: bool = True
    max_candidates: int = 300
    checkpoint: str | None = None
    lam: float = 1.0
    rerun: bool = False
    max_cycles: int = 30  # paper's stopping rule; smaller only for quick checks
    version: str = field(default=grare_sim.__version__)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["orders"], d["scenes"] = list(self.orders), list(self.scenes)
        return d


@dataclass(frozen=True)
class EpisodeTask:
    order: str
    scene_index: int
    episode: int

    @property
    def key(self) -> str:
        return f"{self.order}/s{self.scene_index}/e{self.episode}"


def scene_seed(base: int, scene_index: int, episode: int) -> int:
    """Scene seed of one episode: shared by every order (the pairing)."""
    return int(zlib.crc32(f"{base}/{scene_index}/{episode}".encode()) & 0x7FFFFFFF)


def tasks_for(cfg: BenchConfig, num_scenes: int) -> list[EpisodeTask]:
    scenes = cfg.scenes or tuple(range(1, num_scenes + 1))
    return [EpisodeTask(o, s, e) for s in scenes for e in range(cfg.episodes_per_scene) for o in cfg.orders]


# --- the episode worker -------------------------------------------------------
_WORKER_CACHE: dict = {}


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)  # results must not depend on thread scheduling


def run_episode(cfg: BenchConfig, task: EpisodeTask, out_dir: str | None = None) -> dict:
    """Run one episode in physics and return its record (attempts included)."""
    from grare_sim.detectors.base import make_detector
    from grare_sim.episode import PickLoop
    from grare_sim.ordering import make_order
    from grare_sim.sim import cell as cellmod
    from grare_sim.sim.scene import build_scene
    from grare_sim.sim.suites import recipe
    from grare_sim.viz.recorder import make_recorder

    t0 = time.perf_counter()
    key = ("detector", cfg.detector, cfg.max_candidates)
    if key not in _WORKER_CACHE:
        _WORKER_CACHE[key] = make_detector(cfg.detector, max_candidates=cfg.max_candidates)
    detector = _WORKER_CACHE[key]
    okey = ("order", task.order, cfg.checkpoint, cfg.lam)
    if okey not in _WORKER_CACHE:
        _WORKER_CACHE[okey] = make_order(task.order, seed=cfg.seed, detector=cfg.detector,
                                         checkpoint=cfg.checkpoint, lam=cfg.lam)
    policy = _WORKER_CACHE[okey]
    if hasattr(policy, "rng"):  # the random order restarts from the episode's seed
        policy.rng = np.random.default_rng([cfg.seed, task.scene_index, task.episode])
    sseed = scene_seed(cfg.seed, task.scene_index, task.episode)
    scene = build_scene(recipe(cfg.suite, task.scene_index, sseed))
    rec_path = None
    if cfg.rerun and out_dir:
        rec_path = Path(out_dir) / "rerun" / f"{cfg.detector}-{task.order}-s{task.scene_index}-e{task.episode}.rrd"
        rec_path.parent.mkdir(parents=True, exist_ok=True)
    recorder = make_recorder(str(rec_path) if rec_path else None, scene=scene, model=scene.model)
    loop = PickLoop(scene, detector, planner=cfg.planner, seed=sseed, depth_noise=cfg.depth_noise,
                    on_step=recorder.log_physics if rec_path else None, max_cycles=cfg.max_cycles)
    det_order = make_order("detector")
    attempts = []
    pushed = set()
    while not loop.done:
        obs = loop.observe()
        t = time.perf_counter()
        scores = policy.score(obs.frame, obs.candidates, obs.labels)
        order_s = time.perf_counter() - t
        if rec_path:
            recorder.log_observation(loop.cycle + 1, obs, {"detector": det_order.score(obs.frame, obs.candidates),
                                                           task.order: scores})
        rec = loop.attempt(obs, scores, order_seconds=order_s)
        if rec_path:
            recorder.log_selected(rec.cycle, obs, rec.executed_slot, task.order)
            recorder.log_attempt(rec.cycle, rec)
        pushed |= set(rec.pushed_out)
        attempts.append(rec.to_dict())
    recorder.close()
    # placed: every object a successful attempt delivered (a later release may knock it over the
    # placement bin's wall; it still reached the bin) and any other object now in that bin
    delivered = {a["object"] for a in attempts if a["outcome"] == "success"}
    placed = sorted(delivered | set(loop.objects_in(cellmod.PLACE_BIN)))
    left = loop.remaining()
    loop.close()
    return {
        "key": task.key, "detector": cfg.detector, "order": task.order, "scene": task.scene_index,
        "episode": task.episode, "scene_seed": sseed, "difficulty": scene.recipe.difficulty,
        "objects": list(scene.recipe.object_ids), "objects_total": scene.num_objects,
        "objects_placed": len(placed), "objects_left": len(left),
        "pushed_out": sorted(o for o in pushed if o not in placed and o not in left),
        "end_reason": loop.end_reason, "cycles": loop.cycle, "wall_seconds": time.perf_counter() - t0,
        "sim_seconds": loop.executor.sim_time, "attempts": attempts,
        "rerun": str(rec_path) if rec_path else None,
    }


def _run_task(args):
    cfg_dict, task, out_dir = args
    cfg = BenchConfig(**{**cfg_dict, "orders": tuple(cfg_dict["orders"]), "scenes": tuple(cfg_dict["scenes"])})
    try:
        return run_episode(cfg, task, out_dir)
    except Exception as exc:  # a crash in one episode is a recorded outcome, not the end of the run
        return {"key": task.key, "error": f"{type(exc).__name__}: {exc}", "order": task.order,
                "scene": task.scene_index, "episode": task.episode}


# --- results files --------------------------------------------------------------
def _append(path: Path, rows: list) -> None:
    # a run killed mid-write leaves a torn last line: start on a fresh line so it stays alone
    torn = False
    if path.is_file() and path.stat().st_size:
        with open(path, "rb") as fh:
            fh.seek(-1, os.SEEK_END)
            torn = fh.read(1) != b"\n"
    with open(path, "a") as fh:
        if torn:
            fh.write("\n")
        for r in rows:
            fh.write(json.dumps(r, default=float) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def read_jsonl(path: Path) -> list:
    """Rows of a JSON-lines file; a torn last line (killed mid-write) is skipped."""
    rows = []
    if not path.is_file():
        return rows
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def load_run(out: Path) -> tuple[dict, list]:
    """(config dict, finished episodes with their attempts) of a run directory."""
    cfg_path = out / CONFIG_FILE
    if not cfg_path.is_file():
        raise ConfigError(f"{out} is not a bench run directory (no {CONFIG_FILE}); run `grare-sim bench --out {out}`")
    cfg = json.loads(cfg_path.read_text())
    episodes = {e["key"]: e for e in read_jsonl(out / EPISODES_FILE) if "error" not in e}
    attempts: dict = {}
    for a in read_jsonl(out / ATTEMPTS_FILE):
        attempts.setdefault(a["episode_key"], {})[a["cycle"]] = a  # a rerun episode overwrites its lines
    for key, e in episodes.items():
        e["attempts"] = [attempts.get(key, {})[c] for c in sorted(attempts.get(key, {}))]
    return cfg, list(episodes.values())


def _check_config(out: Path, cfg: BenchConfig) -> None:
    path = out / CONFIG_FILE
    new = cfg.to_dict()
    if path.is_file():
        old = json.loads(path.read_text())
        diff = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
        if diff:
            k = diff[0]
            raise ConfigError(f"{out} holds a run with another configuration ({k}: {old.get(k)!r} there, "
                              f"{new.get(k)!r} now); use a new --out or the same options")
    else:
        out.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(new, indent=2))
        tmp.replace(path)


def run_bench(cfg: BenchConfig, out: Path, workers: int = 1, progress: bool = True) -> list:
    """Run (or resume) a bench; returns every finished episode."""
    from tqdm import tqdm

    from grare_sim.ordering import ORDERS
    from grare_sim.sim.suites import load_suite

    for o in cfg.orders:
        if o not in ORDERS:
            from grare_sim.errors import unknown

            raise unknown("order", o, ORDERS)
    suite = load_suite(cfg.suite)
    for s in cfg.scenes:
        if not 1 <= s <= suite.num_scenes:
            raise ConfigError(f"suite {cfg.suite!r} has no scene {s}; valid scene indices: 1-{suite.num_scenes}")
    if "grare" in cfg.orders:  # fail now, not in a worker, when the checkpoint is missing or bad
        from grare_sim.rerank.checkpoint import default_checkpoint, load_checkpoint

        load_checkpoint(cfg.checkpoint or default_checkpoint(cfg.detector))
    from grare_sim.detectors.base import make_detector

    make_detector(cfg.detector, max_candidates=cfg.max_candidates)
    _check_config(out, cfg)
    _, done = load_run(out)
    finished = {e["key"] for e in done}
    todo = [t for t in tasks_for(cfg, suite.num_scenes) if t.key not in finished]
    episodes = list(done)
    bar = tqdm(total=len(todo) + len(finished), initial=len(finished), desc="bench", unit="ep",
               disable=not progress, dynamic_ncols=True)
    args = [(cfg.to_dict(), t, str(out)) for t in todo]

    def record(result):
        if "error" in result:
            _append(out / EPISODES_FILE, [result])
            bar.write(f"episode {result['key']} failed: {result['error']}")
        else:
            atts = [dict(a, episode_key=result["key"]) for a in result.pop("attempts")]
            _append(out / ATTEMPTS_FILE, atts)
            _append(out / EPISODES_FILE, [result])
            result["attempts"] = atts
            episodes.append(result)
        bar.update(1)
        bar.set_postfix_str(_running(episodes, result), refresh=True)

    if workers <= 1:
        _worker_init()
        for a in args:
            bar.set_description(f"bench {a[1].key}")
            record(_run_task(a))
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")  # MuJoCo's GL contexts do not survive fork
        with ctx.Pool(workers, initializer=_worker_init) as pool:
            for result in pool.imap_unordered(_run_task, args):
                record(result)
    bar.close()
    from grare_sim.report import summarize_run

    summary = summarize_run(cfg.to_dict(), episodes)
    tmp = out / (SUMMARY_FILE + ".tmp")
    tmp.write_text(json.dumps(summary, indent=2, default=float))
    tmp.replace(out / SUMMARY_FILE)
    return episodes


def _running(episodes: list, last: dict) -> str:
    from grare_sim.metrics import executed

    parts = [f"scene {last.get('scene')}"]
    by: dict = {}
    for e in episodes:
        exe = executed(e["attempts"])
        s = by.setdefault(e["order"], [0, 0])
        s[0] += sum(a["outcome"] == "success" for a in exe)
        s[1] += len(exe)
    for o, (succ, n) in sorted(by.items()):
        parts.append(f"GSR[{o}] {100 * succ / n:.0f}%" if n else f"GSR[{o}] -")
    return " ".join(parts)
