"""``grare-sim bench``: the paper's closed-loop protocol, paired across orders, resumable.

Every order runs on the same scenes from the same seeds; only the order
changes. Results live in ``runs/NAME/`` (see :mod:`grare_sim.rundir`):
``config.json`` (the snapshot a resumed run must match), ``attempts.jsonl``
and ``episodes.jsonl`` (append-only; an episode's line is written after its
attempts and marks it finished), and ``summary.json``. One process writes a
run directory at a time (a lock); a run killed at any point loses at most the
episodes in flight, and resuming repairs what a kill or a damaged disk left.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

from grare_sim.bench.worker import (_WORKER_CACHE, _components, _order_key, _pool_worker_init, prepare_scene,
                                    _worker_init, run_episode, scene_seed)
from grare_sim.errors import ConfigError, StorageError
from grare_sim.bench.config import BenchConfig
from grare_sim.bench.paired import run_paired_episode
from grare_sim.loop.episode import PAIRED
from grare_sim.rundir import ATTEMPTS_FILE, CONFIG_FILE, EPISODES_FILE, SUMMARY_FILE, RunDir, config_hash, dumps, \
    write_atomic

__all__ = ["run_bench", "repair_run", "tasks_for", "EpisodeTask"]


@dataclass(frozen=True)
class EpisodeTask:
    order: str  # PAIRED: every order of the run on one scene-episode (grare_sim.bench.paired)
    scene_index: int
    episode: int

    @property
    def key(self) -> str:
        return f"{self.order}/s{self.scene_index}/e{self.episode}"

    def record_keys(self, orders) -> list:
        """Keys of the episode records the task writes (under PAIRED one per order)."""
        names = orders if self.order == PAIRED else (self.order,)
        return [f"{o}/s{self.scene_index}/e{self.episode}" for o in names]


def comparable(episodes: list) -> list:
    """Episodes without their wall-clock fields, sorted by key: what equal runs must share."""
    out = []
    for e in sorted(episodes, key=lambda e: e["key"]):
        e = {k: v for k, v in e.items() if k not in ("wall_seconds", "rerun")}
        e["attempts"] = [{k: v for k, v in a.items() if k != "timings"} for a in e["attempts"]]
        out.append(e)
    return out


def tasks_for(cfg: BenchConfig, num_scenes: int) -> list[EpisodeTask]:
    scenes = cfg.scenes or tuple(range(1, num_scenes + 1))
    orders = (PAIRED,) if cfg.protocol == PAIRED else cfg.orders
    return [EpisodeTask(o, s, e) for s in scenes for e in range(cfg.episodes_per_scene) for o in orders]


# --- the episode worker: grare_sim.bench.worker --------------------------------
def _preflight(cfg_dict: dict) -> str | None:
    """Build the detector and orders as a worker would; the error text, or None."""
    from grare_sim.errors import GrareSimError

    try:
        cfg = _config(cfg_dict)
        _components(cfg)
    except GrareSimError as exc:
        return str(exc)
    if cfg.environment:
        from grare_sim.environment import differences, environment

        diff = differences(cfg.environment, environment())
        if diff:
            return f"this process runs another environment than the run's ({', '.join(diff[:6])}; run's / here)"
    built = _weights(cfg)
    for order, want in cfg.weights.items():  # the checkpoint changed between the driver and this process
        if built.get(order) != want:
            return (f"order {order!r} loads weights {built.get(order)} here, not the run's {want}: "
                    f"the checkpoint changed during the run")
    return None


def _config(cfg_dict: dict) -> BenchConfig:
    return BenchConfig(**{**cfg_dict, "orders": tuple(cfg_dict["orders"]), "scenes": tuple(cfg_dict["scenes"]),
                          "detector_kwargs": dict(cfg_dict.get("detector_kwargs", {})),
                          "weights": dict(cfg_dict.get("weights", {}))})


def _weights(cfg: BenchConfig) -> dict:
    """order -> fingerprint of the weights it scores with (orders that declare one), as built here."""
    out = {}
    for order in cfg.orders:
        fp = getattr(_WORKER_CACHE.get(_order_key(cfg, order)), "fingerprint", None)
        if fp:
            out[order] = str(fp)
    return out


@contextlib.contextmanager
def _one_blas_thread():
    """Worker processes started inside this block run one BLAS thread each (unless the user set a
    number): the workers fill the cores already, and two workers' BLAS threads competing for them
    made the default bench a fifth slower. GEMM results do not depend on the thread count."""
    key = "OPENBLAS_NUM_THREADS"
    ours = key not in os.environ
    if ours:
        os.environ[key] = "1"
    try:
        yield
    finally:
        if ours:
            os.environ.pop(key, None)


def _prepare_task(args):
    cfg_dict, scene_index, episode = args
    t = time.perf_counter()
    try:
        built = prepare_scene(_config(cfg_dict), scene_index, episode)
    except Exception:  # the episode meets the same failure and records it
        built = False
    return built, time.perf_counter() - t


def _prepare_scenes(cfg: BenchConfig, todo: list, pool, progress: bool, log, tqdm) -> None:
    """Build the scenes of ``todo`` (objects, settled piles) once each, before their episodes: in
    parallel, with a progress bar, instead of every order's episode building the same scene at once."""
    scenes = list(dict.fromkeys((t.scene_index, t.episode) for t in todo))
    args = [(cfg.to_dict(), s, e) for s, e in scenes]
    t0 = time.perf_counter()
    bar = tqdm(total=len(args), desc="scenes", unit="scene", disable=not progress, dynamic_ncols=True, leave=False)
    built = 0
    for ok, _ in (map(_prepare_task, args) if pool is None else pool.imap_unordered(_prepare_task, args)):
        built += ok
        bar.update(1)
    bar.close()
    if built:
        rest = "" if built == len(args) else f" (the other {len(args) - built} came from the cache)"
        log(f"grare-sim: built {built} of {len(args)} scenes (objects and settled piles) in "
            f"{time.perf_counter() - t0:.0f} s{rest}")


def _run_task(args):
    cfg_dict, task, out_dir = args
    try:
        if task.order == PAIRED:
            return run_paired_episode(_config(cfg_dict), task, out_dir)
        return run_episode(_config(cfg_dict), task, out_dir)
    except Exception as exc:  # a crash in one episode is a recorded outcome, not the end of the run
        msg = " ".join(str(exc).split())[:300]
        err = {"key": task.key, "error": f"{type(exc).__name__}: {msg}", "order": task.order,
               "scene": task.scene_index, "episode": task.episode,
               "scene_seed": scene_seed(cfg_dict["seed"], task.scene_index, task.episode)}
        if task.order != PAIRED:
            return err
        # the scene-episode failed under every order: one errored record per order, as its episodes
        return {"key": task.key, "protocol": PAIRED, "error": err["error"],
                "episodes": [dict(err, key=k, order=o, protocol=PAIRED)
                             for o, k in zip(cfg_dict["orders"], task.record_keys(cfg_dict["orders"]))]}


# --- results files --------------------------------------------------------------
def repair_run(out: Path) -> tuple:
    """Rewrite a run directory's records keeping only whole, unique, matching ones: (records, dropped)."""
    rd = RunDir(out)
    rd.read_config()  # not a run directory: one line, and nothing made there
    rd.lock()
    try:
        recs = rd.read()
        return recs, rd.repair(recs)
    finally:
        rd.unlock()


BACKENDS = ("local", "ray")


def run_bench(cfg: BenchConfig, out: Path, workers: int = 1, progress: bool = True, log=print,
              backend: str = "local", address: str | None = None) -> list:
    """Run (or resume) a bench; returns every finished episode as stored.

    Everything is checked before the run directory is touched; then the
    directory is locked, its records checked (damaged lines are reported with
    file and line and repaired, see :mod:`grare_sim.rundir`), and only the
    missing episodes run. Errored episodes are recorded outcomes and are not
    run again. ``backend`` 'local' runs ``workers`` processes here; 'ray' runs
    each episode as a Ray task (a local instance of ``workers`` CPUs, or the
    cluster at ``address``); the records are the same either way.
    """
    from tqdm import tqdm

    from grare_sim.sim.suites import load_suite

    from grare_sim.out_paths import check_out_dir

    out = check_out_dir(out)  # a path that cannot be written fails now, not after the episodes
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers must be an integer of at least 1, got {workers!r}")
    if backend not in BACKENDS:
        from grare_sim.errors import unknown

        raise unknown("backend", backend, BACKENDS)
    if address and backend != "ray":
        raise ConfigError("--address names a Ray cluster: use it with --backend ray")
    cfg.validate()
    from grare_sim.detectors.base import check_detector_kwargs

    check_detector_kwargs(cfg.detector, cfg.detector_kwargs)  # its message names only the options it may set
    suite = load_suite(cfg.suite)
    rd = RunDir(out)
    note = None
    if backend == "local":
        workers, note = _local_workers(cfg, rd, suite.num_scenes, workers)
    with contextlib.ExitStack() as stack:
        pool = None
        if backend == "local" and workers > 1:
            import multiprocessing as mp

            # started first, so the workers import and load while the driver checks the configuration
            ctx = mp.get_context("spawn")  # fresh interpreters: no GL, OpenMP or OMPL state shared with the driver
            with _one_blas_thread():
                pool = stack.enter_context(ctx.Pool(workers, initializer=_pool_worker_init,
                                                    initargs=(os.getpid(),)))
        err = _preflight(cfg.to_dict())  # fail now, not in every worker (bad checkpoint, unknown detector)
        if err:
            raise ConfigError(err)
        cfg = _pinned(cfg)
        if (out / CONFIG_FILE).is_file() or rd.has_records():
            rd.check_or_write_config(cfg.to_dict())  # a mismatched run fails before any episode runs
        if backend == "ray":
            from grare_sim.bench.ray_backend import RayPool

            pool = stack.enter_context(RayPool(address, num_cpus=workers))
        if pool is not None:
            err = pool.apply(_preflight, (cfg.to_dict(),))
            if err:
                raise ConfigError(f"{err} in a worker process (a detector or order registered in a script's "
                                  f"`if __name__ == '__main__'` block is not seen there: register it in an "
                                  f"importable module or an entry point, or use --workers 1)")
        existed = out.exists()
        try:
            rd.check_or_write_config(cfg.to_dict())
        except (OSError, StorageError) as exc:  # e.g. no space left for config.json: nothing has run
            if not existed:
                with contextlib.suppress(OSError):
                    out.rmdir()  # only if empty: what this call made
            why = exc if isinstance(exc, StorageError) else \
                f"cannot write the run directory {out}: {exc.strerror or exc}"
            raise StorageError(f"{why}; nothing was run: free space or use another --out") from None
        if note:
            log(note)  # only once the run can start: a command that fails prints its one line alone
        rd.lock()
        try:
            # on a Ray cluster each node has its own cache: scenes are built where their episodes run
            return _run_locked(cfg, rd, suite, pool, progress, log, tqdm, prepare=backend == "local")
        finally:
            rd.unlock()


def _pinned(cfg: BenchConfig) -> BenchConfig:
    """``cfg`` with what a resumed run must reuse filled in: the orders' weights, the paired-state
    code, the suite file's hash and the environment."""
    if not cfg.weights:
        cfg = replace(cfg, weights=_weights(cfg))  # a resumed run must score with the same weights
    if cfg.protocol == PAIRED and not cfg.protocol_code:
        from grare_sim.bench.paired import protocol_code

        cfg = replace(cfg, protocol_code=protocol_code())  # a resumed run must branch and restore as it did
    if not cfg.suite_sha or not cfg.environment:
        from grare_sim.environment import environment
        from grare_sim.sim.suites import suite_sha

        cfg = replace(cfg, suite_sha=cfg.suite_sha or suite_sha(cfg.suite),
                      environment=cfg.environment or environment())
    return cfg


def _local_workers(cfg: BenchConfig, rd: RunDir, num_scenes: int, workers: int) -> tuple[int, str | None]:
    """``workers`` bounded by the episodes left to run and the CPU cores (a process more than either
    only costs its start-up; the records are the same for any number of workers), and the line that
    says so where it is fewer."""
    done = rd.read().keys if (rd.path / CONFIG_FILE).is_file() else set()
    left = sum(t.key not in done for t in tasks_for(cfg, num_scenes))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n = max(1, min(workers, left, cores))
    note = f"grare-sim: {n} worker process(es), not {workers}: {left} episode(s) to run on {cores} CPU core(s)"
    return n, (note if n < workers else None)


def _run_locked(cfg, rd: RunDir, suite, pool, progress, log, tqdm, prepare: bool = True) -> list:
    out = rd.path
    h = config_hash(cfg.to_dict())
    recs = rd.read()
    if rd.needs_repair(recs):
        for p in recs.problems[:20]:
            log(f"grare-sim: {out / p.file}:{p.line}: {p.reason}")
        if len(recs.problems) > 20:
            log(f"grare-sim: ... {len(recs.problems) - 20} more damaged records")
        if recs.in_flight:
            log(f"grare-sim: {len(recs.in_flight)} attempt line(s) of episodes in flight when the run stopped")
        n = rd.repair(recs)
        log(f"grare-sim: repaired {out}: kept {len(recs.episodes) + len(recs.errors)} episodes, moved {n} "
            f"line(s) to {out / 'rejected.jsonl'}")
        recs = rd.read()
    finished = recs.keys
    todo = [t for t in tasks_for(cfg, suite.num_scenes) if not set(t.record_keys(cfg.orders)) <= finished]
    # the largest piles first: the longest episodes do not end the run on one worker alone
    todo.sort(key=lambda t: -suite.group(t.scene_index).count[1])
    episodes = list(recs.episodes)
    errors = list(recs.errors)
    if prepare and todo:
        _prepare_scenes(cfg, todo, pool, progress, log, tqdm)
    tasks = len(tasks_for(cfg, suite.num_scenes))
    bar = tqdm(total=tasks, initial=tasks - len(todo), desc="bench", unit="ep",
               disable=not progress, dynamic_ncols=True)
    args = [(cfg.to_dict(), t, str(out)) for t in todo]

    def record(result):
        # a paired-state task's records: one per order (those a killed run already stored are kept)
        parts = [e for e in result["episodes"] if e["key"] not in finished] if "episodes" in result else [result]
        if "error" in result:
            rd.append(EPISODES_FILE, parts, h)
            errors.extend(parts)
            bar.write(f"episode {result['key']} failed: {result['error']}")
        else:
            atts = []
            for e in parts:
                e["attempts"] = [dict(a, episode_key=e["key"]) for a in e["attempts"]]
                atts += e["attempts"]
            rd.append(ATTEMPTS_FILE, atts, h)  # each file in one write: attempts first, as for one episode
            rd.append(EPISODES_FILE, [{k: v for k, v in e.items() if k != "attempts"} for e in parts], h)
            episodes.extend(parts)
        bar.update(1)
        bar.set_postfix_str(_running(episodes, result), refresh=True)

    if pool is None:
        _worker_init()
        for a in args:
            bar.set_description(f"bench {a[1].key}")
            record(_run_task(a))
    else:
        for result in pool.imap_unordered(_run_task, args):
            record(result)
    bar.close()
    from grare_sim.bench.report import summarize_run

    final = rd.read()
    summary = summarize_run(cfg.to_dict(), final.episodes, errors=final.errors, skipped=final.skipped())
    try:
        write_atomic(out / SUMMARY_FILE, dumps(summary, indent=2))
    except StorageError as exc:
        raise StorageError(f"{exc}; every episode is recorded: free space and run `grare-sim report {out}` "
                           f"for the tables") from None
    return final.episodes  # as stored: what a later report reads


def _running(episodes: list, last: dict) -> str:
    from grare_sim.metrics.closed_loop import executed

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
