"""GraRe training data on disk: the shard format, the manifest, and a RAM dataset over a directory.

One compressed shard per frame (``<suite>-s<seed>-i<index>-v<view>.npz``,
arrays :data:`SHARD_KEYS`, written by :mod:`grare_sim.rerank.dataset`), written
atomically (:func:`write_shard`), and one ``manifest.json`` per directory.

:class:`ShardDataset` loads all shards of a directory into RAM and splits them
scene-level: 10 % of the scenes (keyed by suite, scene index, scene seed) go to
validation, drawn with split seed 7 (paper Table ``optimization_hparams``).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grare_sim.errors import ConfigError, DataError, GrareSimError
from grare_sim.perception import DEFAULT_MASKS  # what inference sees: the dataset's masks unless --masks says otherwise
from grare_sim.rerank.config import GraReConfig

__all__ = ["DATASET_VERSION", "SHARD_VERSION", "SHARD_KEYS", "PREPARE_FIELDS", "VAL_FRACTION", "SPLIT_SEED",
           "shard_name", "write_shard", "shard_ok", "FrameRecord", "ShardDataset", "scene_split", "read_manifest",
           "DatasetError", "DEFAULT_LABELS", "DEFAULT_MASKS"]

#: Version of the manifest / directory layout.
DATASET_VERSION = 1
#: Version of one shard's content (stored in every shard as ``shard_version``).
SHARD_VERSION = 1
#: Paper Table optimization_hparams: validation split 10 %, scene-level, seed 7.
VAL_FRACTION = 0.10
SPLIT_SEED = 7
#: Label mode of ``grare-sim dataset`` unless ``--labels`` says otherwise.
DEFAULT_LABELS = "pad"

#: GraReConfig fields that :func:`prepare_frame` uses: a model trained on a
#: dataset must agree with the dataset on these (the others only act in
#: :func:`features_from_inputs` and the network, and may differ freely).
PREPARE_FIELDS = ("voxel_size_mm", "cloud_stride", "max_depth", "object_points", "prompt_radius_mm",
                  "mask_min_area_px", "mask_max_area_frac")

SHARD_KEYS = (
    "shard_version",
    # FrameInputs
    "scene_points", "object_points", "object_counts", "object_index",
    # candidates
    "grasps", "detector_rank",
    # labels and object class per candidate
    "mu", "collision", "empty", "object_id", "object_class",
    # identity
    "suite", "scene_index", "scene_seed", "view", "difficulty", "detector",
)

MANIFEST = "manifest.json"
_SHARD_RE = re.compile(r"^(?P<suite>.+)-s(?P<seed>-?\d+)-i(?P<index>\d+)-v(?P<view>\d+)\.npz$")


class DatasetError(GrareSimError):
    """Frames could not be generated, or a dataset directory is unusable."""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def shard_name(suite: str, seed: int, index: int, view: int) -> str:
    return f"{suite}-s{int(seed)}-i{int(index)}-v{int(view)}.npz"


def write_shard(path, arrays: dict) -> None:
    """``np.savez_compressed`` to a temporary name in the same directory, then ``os.replace``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _load_shard(path) -> dict:
    """All arrays of a shard (decompressed: a corrupt member fails here, not later)."""
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    missing = [k for k in SHARD_KEYS if k not in d]
    if missing:
        raise DataError(f"missing keys {missing}")
    if int(d["shard_version"]) != SHARD_VERSION:
        raise DataError(f"shard version {int(d['shard_version'])}, expected {SHARD_VERSION}")
    k = len(d["grasps"])
    for key in ("detector_rank", "mu", "collision", "empty", "object_id", "object_class", "object_index"):
        if len(d[key]) != k:
            raise DataError(f"{key} has {len(d[key])} rows, grasps {k}")
    return d


def shard_ok(path) -> bool:
    """True when ``path`` exists and loads completely as a current shard."""
    try:
        _load_shard(path)
        return True
    except Exception:
        return False


def read_manifest(data_dir) -> dict | None:
    path = Path(data_dir) / MANIFEST
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"dataset manifest {path} is unreadable ({_one_line(exc)}); "
                           "delete it to start over") from exc


# ---------------------------------------------------------------------------
# Loading for training
# ---------------------------------------------------------------------------
@dataclass
class FrameRecord:
    """One frame in RAM: compact inputs, candidates and loss targets (numpy)."""

    name: str
    key: tuple  # (suite, scene index, scene seed): the split unit
    view: int
    difficulty: str
    detector: str
    inputs: object  # FrameInputs
    cands: object  # GraspCandidates
    mu: np.ndarray  # (K,) float32
    collision: np.ndarray  # (K,) bool
    empty: np.ndarray  # (K,) bool
    object_class: np.ndarray  # (K,) int64, -1 = none

    def __len__(self) -> int:
        return len(self.mu)


def scene_split(keys, val_fraction: float = VAL_FRACTION, seed: int = SPLIT_SEED) -> set:
    """The validation scenes among ``keys``: round(val_fraction * n) (>= 1 when n >= 2), seeded."""
    uniq = sorted(set(tuple(k) for k in keys), key=lambda k: (str(k[0]), int(k[1]), int(k[2])))
    if len(uniq) < 2 or val_fraction <= 0:
        return set()
    n_val = min(len(uniq) - 1, max(1, int(round(val_fraction * len(uniq)))))
    perm = np.random.default_rng(seed).permutation(len(uniq))
    return {uniq[i] for i in perm[:n_val]}


class ShardDataset:
    """All shards of a directory in RAM, split scene-level into train / validation.

    Args:
        data_dir: directory written by :func:`generate_dataset`.
        cfg: the training config; its feature-construction fields
            (:data:`PREPARE_FIELDS`) must match the dataset's.
        val_fraction / split_seed: scene-level validation split (10 %, seed 7).
        progress: tqdm bar while loading.

    Attributes:
        frames: list of :class:`FrameRecord` (sorted by shard name);
        train_idx / val_idx: frame indices of each side; val_scenes: the held-out scene keys.

    Raises:
        ConfigError: missing directory, no shards, unreadable shard, another feature config.
    """

    def __init__(self, data_dir, cfg: GraReConfig | None = None, val_fraction: float = VAL_FRACTION,
                 split_seed: int = SPLIT_SEED, progress: bool = False):
        from tqdm import tqdm

        from grare_sim.rerank.inputs import FrameInputs
        from grare_sim.types import GraspCandidates

        self.data_dir = Path(data_dir)
        if not self.data_dir.is_dir():
            raise ConfigError(f"dataset directory {self.data_dir} does not exist; "
                              f"create it with: grare-sim dataset --detector antipodal --suite train "
                              f"--frames N --out {self.data_dir}")
        paths = sorted(p for p in self.data_dir.glob("*.npz") if _SHARD_RE.match(p.name))
        if not paths:
            raise ConfigError(f"dataset directory {self.data_dir} holds no shards "
                              f"(<suite>-s<seed>-i<index>-v<view>.npz); write them with grare-sim dataset")
        self.manifest = read_manifest(self.data_dir) or {}
        cfg = cfg or GraReConfig()
        fc = self.manifest.get("feature_config")
        if fc:
            diff = [f"{k}={fc[k]!r} (config {getattr(cfg, k)!r})" for k in PREPARE_FIELDS
                    if k in fc and _differs(fc[k], getattr(cfg, k))]
            if diff:
                raise ConfigError(f"dataset {self.data_dir} was prepared with other feature settings: "
                                  f"{', '.join(diff)}; regenerate it or use its settings")
        self.frames: list[FrameRecord] = []
        detectors, modes, sources = set(), set(), set()
        for p in tqdm(paths, desc="load shards", unit="shard", disable=not progress, leave=False):
            try:
                d = _load_shard(p)
            except Exception as exc:
                raise ConfigError(f"shard {p} is unreadable ({_one_line(exc)}); rerun grare-sim dataset "
                                  f"on {self.data_dir} to regenerate it") from None
            if d["object_points"].ndim != 3 or d["object_points"].shape[1] != cfg.object_points:
                raise ConfigError(f"shard {p} has object point sets of shape {d['object_points'].shape}, "
                                  f"config object_points={cfg.object_points}")
            grasps = d["grasps"]
            cands = GraspCandidates.from_graspnet_array(grasps.reshape(-1, 17))
            cands.detector_rank = np.asarray(d["detector_rank"], np.int64)
            detectors.add(str(d["detector"]))
            if "label_mode" not in d or "mask_source" not in d:
                raise ConfigError(f"shard {p} names no label mode or mask source (written before grare-sim "
                                  f"0.2.0); regenerate the dataset with grare-sim dataset into another --out")
            modes.add(str(d["label_mode"]))
            sources.add(str(d["mask_source"]))
            self.frames.append(FrameRecord(
                name=p.name, key=(str(d["suite"]), int(d["scene_index"]), int(d["scene_seed"])),
                view=int(d["view"]), difficulty=str(d["difficulty"]), detector=str(d["detector"]),
                inputs=FrameInputs.from_arrays(d), cands=cands, mu=np.asarray(d["mu"], np.float32),
                collision=np.asarray(d["collision"], bool), empty=np.asarray(d["empty"], bool),
                object_class=np.asarray(d["object_class"], np.int64)))
        if len(detectors) > 1:
            raise ConfigError(f"dataset {self.data_dir} mixes detectors {sorted(detectors)}; one detector per dataset")
        self.detector = detectors.pop()
        held = self.manifest.get("labels", next(iter(modes)))
        if modes != {held}:
            raise ConfigError(f"dataset {self.data_dir} mixes label modes (manifest {held}, shards "
                              f"{', '.join(sorted(modes))}); one label mode per dataset")
        self.labels = held  # label mode of the training targets
        held = self.manifest.get("masks", next(iter(sources)))
        if sources != {held}:
            raise ConfigError(f"dataset {self.data_dir} mixes object masks (manifest {held}, shards "
                              f"{', '.join(sorted(sources))}); one mask provider per dataset")
        self.masks = held  # object masks of the stored context
        self.val_scenes = scene_split([f.key for f in self.frames], val_fraction, split_seed)
        self.val_idx = [i for i, f in enumerate(self.frames) if f.key in self.val_scenes]
        self.train_idx = [i for i, f in enumerate(self.frames) if f.key not in self.val_scenes]

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def scenes(self) -> list[tuple]:
        return sorted({f.key for f in self.frames})

    def candidates(self, idx=None) -> int:
        idx = range(len(self.frames)) if idx is None else idx
        return int(sum(len(self.frames[i]) for i in idx))

    def summary(self) -> dict:
        suites = sorted({f.key[0] for f in self.frames})
        return {"frames": len(self.frames), "scenes": len(self.scenes), "suites": suites, "detector": self.detector,
                "labels": self.labels, "masks": self.masks,
                "train_frames": len(self.train_idx), "val_frames": len(self.val_idx),
                "train_scenes": len(self.scenes) - len(self.val_scenes), "val_scenes": len(self.val_scenes),
                "train_candidates": self.candidates(self.train_idx), "val_candidates": self.candidates(self.val_idx)}


def _differs(a, b) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return abs(float(a) - float(b)) > 1e-9
    return a != b
