"""GraRe training data: ``grare-sim dataset`` renders, labels and stores one compressed shard per frame.

``grare-sim dataset`` (:func:`generate_dataset`) renders the frames of a suite
(:func:`grare_sim.labelled_frames.frame_slots`), runs the frozen detector, labels the
candidates analytically and stores per frame one shard::

    <out_dir>/<suite>-s<seed>-i<index>-v<view>.npz

holding (see :data:`SHARD_KEYS`) the compact
:class:`~grare_sim.rerank.inputs.FrameInputs` arrays (scene cloud, object
point sets, object row per candidate; built by
:func:`~grare_sim.rerank.inputs.prepare_frame` with the default
:class:`GraReConfig`'s feature-construction settings), the candidates
(GraspNet ``(K, 17)`` array plus the detector rank), the labels (``mu``,
``collision``, ``empty``, ``object_id``), the object-library class of each
candidate's labelled object (-1 when none), and the frame's identity (suite,
scene index, scene seed, view, difficulty, detector). About 85 KB a frame.

Label mode (``--labels``, :data:`grare_sim.labels.LABEL_MODES`): ``pad`` (the 2F-85 pad model,
:mod:`grare_sim.labels.labeler`) or ``graspnet`` (the official evaluator's fingertip-line model). One mode per
directory: the manifest's ``labels`` (and every shard's ``label_mode``) names it, a rerun with another mode is
refused, and the training data hands it to the checkpoint's meta and model card.

Object masks (``--masks``, :data:`grare_sim.perception.MASK_PROVIDERS`): the object context stored in a shard
is cut by our RGB-D segmenter (``own``, the default: what GraRe sees at inference) or by the simulator's
segmentation (``truth``). One provider per directory, like the label mode (manifest ``masks``, shard
``mask_source``). A dataset without these fields (written before 0.2.0) is refused in one line.

Crash safety: every shard is written to a temporary name in ``out_dir`` and moved into place with
``os.replace``; a rerun skips shards that exist and load completely and regenerates missing or unreadable
(truncated, corrupt) ones, so a crash loses at most the frames in flight. Two runs must not write into the
same directory at the same time.

Frames are spread over ``workers`` processes started with the ``spawn`` context (MuJoCo's EGL rendering does
not survive ``fork``); each worker builds its own :class:`~grare_sim.labelled_frames.FrameSource` and detector
and works through whole scenes (all views of a scene go to one worker, so a scene is built once).

:class:`~grare_sim.rerank.shards.ShardDataset` (:mod:`grare_sim.rerank.shards`, the on-disk
format and its loading) reads them back; its names stay importable from here.
"""

from __future__ import annotations

import json
import os
import time
from collections import defaultdict
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from grare_sim.errors import ConfigError, DataError
from grare_sim.rerank.config import GraReConfig
from grare_sim.rerank.shards import (DATASET_VERSION, DEFAULT_LABELS, DEFAULT_MASKS, MANIFEST, PREPARE_FIELDS,
                                     SHARD_VERSION, DatasetError, _one_line, read_manifest, shard_name,
                                     shard_ok, write_shard)

__all__ = ["shard_arrays", "generate_dataset"]


# ---------------------------------------------------------------------------
# Shards
# ---------------------------------------------------------------------------
def shard_arrays(lf, detector_name: str, cfg: GraReConfig | None = None, labels: str = DEFAULT_LABELS,
                 masks: str = "truth") -> dict:
    """One :class:`~grare_sim.labelled_frames.LabelledFrame` -> the shard's arrays (see :data:`SHARD_KEYS`).

    ``labels``: the label mode stored; the frame's labels of that mode when it carries several
    (``label_modes``), else its ``labels``.
    """
    from grare_sim.perception import make_mask_provider
    from grare_sim.rerank.inputs import prepare_frame

    cfg = cfg or GraReConfig()
    label_mode = labels
    modes = getattr(lf, "label_modes", None) or {}
    if modes and label_mode not in modes:
        raise DataError(f"the frame carries {', '.join(modes)} labels, not {label_mode}")
    cands, labels = lf.candidates, modes.get(label_mode, lf.labels)
    inputs = prepare_frame(lf.frame, cands, cfg, mask_provider=make_mask_provider(masks, cfg))
    oid = np.asarray(labels.object_id, dtype=np.int64).reshape(-1)
    classes = np.asarray(lf.class_index, dtype=np.int64).reshape(-1)
    known = (oid >= 0) & (oid < len(classes))
    obj_class = np.where(known, classes[np.clip(oid, 0, max(len(classes) - 1, 0))] if len(classes) else -1, -1)
    out = dict(inputs.to_arrays())
    out.update(
        shard_version=np.int64(SHARD_VERSION),
        grasps=cands.to_graspnet_array(),
        detector_rank=np.asarray(cands.detector_rank, dtype=np.int64),
        mu=np.asarray(labels.mu, dtype=np.float32),
        collision=np.asarray(labels.collision, dtype=bool),
        empty=np.asarray(labels.empty, dtype=bool),
        object_id=oid,
        object_class=np.asarray(obj_class, dtype=np.int64),
        suite=np.array(str(lf.suite)),
        scene_index=np.int64(lf.scene_index),
        scene_seed=np.int64(lf.scene_seed),
        view=np.int64(lf.view),
        difficulty=np.array(str(lf.difficulty)),
        detector=np.array(str(detector_name)),
        label_mode=np.array(str(label_mode)),
        mask_source=np.array(str(masks)),
    )
    return out


# ---------------------------------------------------------------------------
# Generation
# ---------------------------------------------------------------------------
def _default_producer(suite: str, seed: int, detector_name: str, detector_kwargs: dict,
                      labels: str = DEFAULT_LABELS):
    """A frame source (``get(index, view) -> LabelledFrame``, ``close()``) for one worker."""
    from grare_sim.detectors.base import make_detector
    from grare_sim.labelled_frames import FrameSource

    return FrameSource(suite, seed, make_detector(detector_name, **detector_kwargs), label_modes=(labels,))


_WORKER: dict = {}


def _worker_init(producer, suite, seed, detector_name, detector_kwargs, out_dir, labels=DEFAULT_LABELS,
                 masks="truth"):
    try:
        import torch

        torch.set_num_threads(1)
    except Exception:  # pragma: no cover - torch is a dependency
        pass
    _WORKER.clear()
    _WORKER.update(producer=producer, args=(suite, seed, detector_name, dict(detector_kwargs)),
                   out_dir=Path(out_dir), source=None, labels=labels, masks=masks)


def _worker_source():
    if _WORKER["source"] is None:
        _WORKER["source"] = _WORKER["producer"](*_WORKER["args"])
    return _WORKER["source"]


def _make_frame(index: int, view: int) -> dict:
    """Render + detect + label + prepare + write one frame; a summary dict (never raises)."""
    suite, seed, detector_name, _ = _WORKER["args"]
    t = time.perf_counter()
    name = shard_name(suite, seed, index, view)
    try:
        lf = _worker_source().get(index, view)
        t_get = time.perf_counter() - t
        arrays = shard_arrays(lf, detector_name, labels=_WORKER["labels"], masks=_WORKER["masks"])
        write_shard(_WORKER["out_dir"] / name, arrays)
        timings = {k: float(v) for k, v in (getattr(lf, "timings", None) or {}).items()}
        timings["frame"] = t_get  # scene build (when new) + render + detect + label
        timings["prepare_write"] = time.perf_counter() - t - t_get
        return {"shard": name, "candidates": len(lf.candidates), "seconds": time.perf_counter() - t, "error": None,
                "timings": timings}
    except Exception as exc:
        return {"shard": name, "candidates": 0, "seconds": time.perf_counter() - t, "error": _one_line(exc),
                "timings": {}}


def _make_scene(task) -> list[dict]:
    index, views = task
    return [_make_frame(index, v) for v in views]


def _close_worker():
    src = _WORKER.get("source")
    if src is not None and hasattr(src, "close"):
        src.close()
    _WORKER["source"] = None


@contextmanager
def _single_thread_env():
    """Children inherit one BLAS/OpenMP thread each (the workers share the cores)."""
    keys = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    old = {k: os.environ.get(k) for k in keys}
    os.environ.update({k: "1" for k in keys})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _write_manifest(out_dir: Path, manifest: dict) -> None:
    path = out_dir / MANIFEST
    tmp = path.with_name(f".{MANIFEST}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def _update_manifest(out_dir: Path, detector_name: str, run: dict, labels: str = DEFAULT_LABELS,
                     masks: str = DEFAULT_MASKS) -> dict:
    """Add / replace this (suite, seed) run in the manifest; one detector and one label mode per directory."""
    from grare_sim.version import __version__

    cfg = GraReConfig()
    manifest = read_manifest(out_dir) or {"version": DATASET_VERSION, "detector": detector_name, "runs": [],
                                          "labels": labels, "masks": masks}
    if manifest.get("version") != DATASET_VERSION:
        raise DatasetError(f"dataset {out_dir} has manifest version {manifest.get('version')!r}; "
                           f"valid choices: {DATASET_VERSION} (use another --out)")
    if manifest.get("detector") != detector_name:
        raise DatasetError(f"dataset {out_dir} holds frames of detector {manifest.get('detector')!r}, "
                           f"not {detector_name!r}; use another --out")
    if "labels" not in manifest or "masks" not in manifest:
        raise DatasetError(f"dataset {out_dir}'s manifest names no label mode or mask source (written before "
                           f"grare-sim 0.2.0); use another --out")
    held = manifest["labels"]
    if held != labels:
        raise DatasetError(f"dataset {out_dir} holds {held} labels, not {labels}; use --labels {held} "
                           f"to resume it or another --out")
    manifest["labels"] = labels
    held = manifest["masks"]
    if held != masks:
        raise DatasetError(f"dataset {out_dir} holds {held} object masks, not {masks}; use --masks {held} "
                           f"to resume it or another --out")
    manifest["masks"] = masks
    features = {k: getattr(cfg, k) for k in PREPARE_FIELDS}
    if manifest.get("feature_config", features) != features:
        raise DatasetError(f"dataset {out_dir} was prepared with feature settings {manifest['feature_config']}, "
                           f"the code now uses {features}; use another --out")
    manifest["feature_config"] = features
    manifest["shard_version"] = SHARD_VERSION
    manifest["grare_sim_version"] = __version__
    same = lambda r: (r.get("suite"), r.get("seed")) == (run["suite"], run["seed"])  # noqa: E731
    prev = next((r for r in manifest.get("runs", []) if same(r)), None)
    run = dict(run)
    if prev is not None and prev.get("detector_kwargs", {}) != run["detector_kwargs"]:
        raise DatasetError(f"dataset {out_dir} holds {run['suite']} seed {run['seed']} frames made with detector "
                           f"arguments {prev.get('detector_kwargs', {})}, not {run['detector_kwargs']}; "
                           f"use another --out")
    if prev is not None and int(prev.get("frames", 0)) > run["frames"]:
        # A smaller request over a larger earlier run: the directory still holds the larger one.
        run.update(frames=int(prev["frames"]), complete=bool(prev.get("complete")) and run["complete"],
                   shards=max(int(prev.get("shards", 0)), int(run.get("shards", 0))))
    runs = [r for r in manifest.get("runs", []) if not same(r)]
    manifest["runs"] = sorted(runs + [run], key=lambda r: (str(r["suite"]), int(r["seed"])))
    _write_manifest(out_dir, manifest)
    return manifest


def _checked_producer(detector_name: str, frames: int, workers: int, labels: str, masks: str, producer):
    """The frame producer, after every argument is checked (one line each)."""
    from grare_sim.errors import unknown
    from grare_sim.labels import check_label_mode
    from grare_sim.perception import MASK_PROVIDERS
    check_label_mode(labels)
    if masks not in MASK_PROVIDERS:
        raise unknown("mask provider", masks, MASK_PROVIDERS)
    if int(frames) < 1:
        raise ConfigError(f"--frames must be >= 1, got {frames}")
    if int(workers) < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if producer is not None:
        return producer
    from grare_sim.detectors.base import available_detectors

    if detector_name not in available_detectors():
        raise unknown("detector", detector_name, available_detectors())
    from functools import partial
    return partial(_default_producer, labels=labels)  # picklable for spawn


def _run_scenes(tasks: list, workers: int, init_args: tuple, collect) -> None:
    """Make every scene's frames, here (one worker or one scene) or in a spawned pool; ``collect`` each result."""
    if workers == 1 or len(tasks) == 1:
        _worker_init(*init_args)
        try:
            for task in tasks:
                collect(_make_scene(task))
        finally:
            _close_worker()
        return
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    with _single_thread_env():
        pool = ctx.Pool(min(workers, len(tasks)), initializer=_worker_init, initargs=init_args)
    try:
        for rows in pool.imap_unordered(_make_scene, tasks, chunksize=1):
            collect(rows)
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()


def generate_dataset(detector_name: str, suite: str, frames: int, out_dir, seed: int = 0, workers: int = 2,
                     detector_kwargs: dict | None = None, progress: bool = True, _producer=None,
                     labels: str = DEFAULT_LABELS, masks: str = DEFAULT_MASKS) -> dict:
    """Render, detect, label and store ``frames`` frames of ``suite`` as shards in ``out_dir``.

    Args:
        detector_name: registered detector (``make_detector``).
        suite: suite name (envs/<suite>.toml); frame f is scene ``1 + f % num_scenes``, view
            ``f // num_scenes`` (:func:`grare_sim.labelled_frames.frame_slots`).
        frames: number of frames (>= 1).
        seed: base seed of the scenes and the depth noise (FrameSource seed).
        workers: worker processes (``spawn``); 1 runs in this process.
        detector_kwargs: passed to ``make_detector`` (e.g. ``max_candidates``).
        labels: label mode of the shards (``pad`` or ``graspnet``); the directory keeps one.
        masks: object masks of the stored object context (``own`` or ``truth``); the directory keeps one.
        _producer: test seam, a picklable ``(suite, seed, detector_name, detector_kwargs) -> source``
            with ``source.get(index, view) -> LabelledFrame`` (default: a FrameSource).

    Returns:
        summary dict: frames, written, skipped, failed, candidates (written frames), seconds,
        seconds_per_frame (per written frame, wall clock), errors (first few).

    Raises:
        ConfigError: bad arguments; DatasetError: the directory holds another detector's frames
            or another label mode.
    """
    from tqdm import tqdm

    from grare_sim.sim.suites import load_suite

    _producer = _checked_producer(detector_name, frames, workers, labels, masks, _producer)
    detector_kwargs = dict(detector_kwargs or {})
    suite_obj = load_suite(suite)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    from grare_sim.labelled_frames import frame_slots

    slots = frame_slots(suite_obj.num_scenes, int(frames))
    run = {"suite": suite_obj.name, "seed": int(seed), "frames": int(frames), "detector_kwargs": detector_kwargs,
           "complete": False}
    _update_manifest(out_dir, detector_name, run, labels, masks)
    for stale in out_dir.glob(".*.npz.*.tmp"):  # left by a killed run (one run per directory at a time)
        stale.unlink(missing_ok=True)

    t0 = time.perf_counter()
    pending = defaultdict(list)
    skipped = 0
    for index, view in slots:
        if shard_ok(out_dir / shard_name(suite_obj.name, seed, index, view)):
            skipped += 1
        else:
            pending[index].append(view)
    tasks = [(i, sorted(v)) for i, v in sorted(pending.items())]
    n_pending = sum(len(v) for _, v in tasks)
    results: list[dict] = []
    bar = tqdm(total=len(slots), initial=skipped, desc=f"dataset {suite_obj.name}", unit="frame",
               disable=not progress, dynamic_ncols=True)

    def _collect(rows):
        for r in rows:
            results.append(r)
            bar.update(1)
        bar.set_postfix(cands=sum(r["candidates"] for r in results),
                        failed=sum(r["error"] is not None for r in results), refresh=False)

    init_args = (_producer, suite_obj.name, int(seed), detector_name, detector_kwargs, str(out_dir), labels, masks)
    try:
        if n_pending:
            _run_scenes(tasks, int(workers), init_args, _collect)
    finally:
        bar.close()

    seconds = time.perf_counter() - t0
    failed = [r for r in results if r["error"] is not None]
    written = len(results) - len(failed)
    n_cands = sum(r["candidates"] for r in results if r["error"] is None)
    run["complete"] = not failed
    run["shards"] = skipped + written
    _update_manifest(out_dir, detector_name, run, labels, masks)
    stages: defaultdict[str, float] = defaultdict(float)
    for r in results:
        for k, v in r.get("timings", {}).items():
            stages[k] += v
    summary: dict[str, Any] = {"frames": len(slots), "written": written, "skipped": skipped, "failed": len(failed),
               "candidates": n_cands, "seconds": seconds,
               "seconds_per_frame": seconds / written if written else 0.0,
               "stage_seconds": dict(stages),  # summed over workers (CPU-side wall time per stage)
               "errors": [f"{r['shard']}: {r['error']}" for r in failed[:5]], "out_dir": str(out_dir)}
    line = (f"dataset {out_dir}: {len(slots)} frames ({written} written, {skipped} shards skipped, "
            f"{len(failed)} failed), {n_cands} candidates, {seconds:.1f} s")
    if written:
        line += f" ({summary['seconds_per_frame']:.2f} s/frame)"
    if progress:
        print(line)
        for e in summary["errors"]:
            print(f"  failed: {e}")
    summary["line"] = line
    return summary


