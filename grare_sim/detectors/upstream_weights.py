"""Published weights of the ported detectors: where the file is, its official link, its recorded checksum,
and the strict state-dict conversion.

See :mod:`grare_sim.detectors.upstream` (the adapter) for the rules and
:mod:`grare_sim.detectors.weights_store` for downloading and installing the files.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Callable, Mapping

import numpy as np

from ..errors import CheckpointError, ConfigError, DetectorError
from ..paths import cache_dir

#: Sub-folder of the user cache holding the published weight files.
WEIGHTS_SUBDIR = "weights"
#: File in the weights folder recording each installed file's size and SHA-256.
MANIFEST = "manifest.json"

_DRIVE = "https://drive.google.com/file/d/{}/view?usp=sharing"
#: detector -> variant -> the official download link (a GitHub release asset or a Google Drive file), as the
#: upstream README gives it.
OFFICIAL_URLS: Mapping[str, Mapping[str, str]] = {
    "eg": {"realsense": "https://github.com/iSEE-Laboratory/EconomicGrasp/releases/download/v1/"
                        "economicgrasp_realsense.tar",
           "kinect": "https://github.com/iSEE-Laboratory/EconomicGrasp/releases/download/v1/economicgrasp_kinect.tar"},
    "gn": {"realsense": _DRIVE.format("1hd0G8LN6tRpi4742XOTEisbTXNZ-1jmk"),
           "kinect": _DRIVE.format("1vK-d0yxwyJwXHYWOtH1bDMoe--uZ2oLX")},
}
#: detector -> the page to fetch the files from by hand (no per-file link is published).
BY_HAND: Mapping[str, str] = {
    "sbg": "https://drive.google.com/drive/folders/1Y2o0uAbhS6-yZhPkKMAAnL0tCpbiJfk0",
}


@dataclass(frozen=True)
class PublishedWeights:
    """Where a detector's published weights come from.

    Attributes:
        detector: registry name (``"gn"``).
        files: variant -> published file name (``{"realsense": "checkpoint-rs.tar", ...}``).
        page: the page the files are linked from.
    """

    detector: str
    files: Mapping[str, str]
    page: str


def weights_dir(detector: str | None = None) -> Path:
    """The documented weights folder ``<user cache>/weights[/<detector>]`` (not created here)."""
    base = cache_dir() / WEIGHTS_SUBDIR
    return base / detector if detector else base


def official_url(detector: str, variant: str) -> str | None:
    """The official download link of one published file (None: fetched by hand, see :data:`BY_HAND`)."""
    return OFFICIAL_URLS.get(detector, {}).get(variant)


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def manifest_path() -> Path:
    """``<weights folder>/manifest.json``."""
    return weights_dir() / MANIFEST


def read_manifest() -> dict:
    """``"<detector>/<file>" -> {"size", "sha256", "source", ...}`` ({} when nothing is recorded yet).

    Raises:
        CheckpointError: the manifest is not a JSON object.
    """
    path = manifest_path()
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"weights manifest {path} is unreadable ({type(exc).__name__}); delete it and "
                              f"import or fetch the weights again to re-record their checksums") from exc
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise CheckpointError(f"weights manifest {path} is not a JSON object of records; delete it and import or "
                              f"fetch the weights again to re-record their checksums")
    return data


def check_recorded(path: str | os.PathLike, detector: str, fname: str, what: str = "load") -> dict | None:
    """Compare ``path`` with the size and SHA-256 recorded for ``<detector>/<fname>``; the record, or None.

    Raises:
        CheckpointError: the size or the SHA-256 differs (one line naming both and the way out).
    """
    rec = read_manifest().get(f"{detector}/{fname}")
    if rec is None:
        return None
    size = os.path.getsize(path)
    if size != rec.get("size"):
        got, want = f"{size} bytes", f"{rec.get('size')} bytes"
    else:
        got, want = sha256_file(path), rec.get("sha256")
        if got == want:
            return rec
        got, want = f"SHA-256 {got}", f"SHA-256 {want}"
    raise CheckpointError(f"refusing to {what} {path}: it is {got}, but {detector}/{fname} was recorded as {want} "
                          f"in {manifest_path()}; fetch or import the right file, or pass --force to "
                          f"grare-sim weights fetch/import to record a new one")


def resolve_checkpoint(weights: PublishedWeights, checkpoint: str | os.PathLike | None = None,
                       variant: str = "realsense") -> Path:
    """The checkpoint file to load: ``checkpoint`` if given, else ``weights_dir(detector) / file``.

    A file of the weights folder is checked against the size and SHA-256
    recorded when it was installed (``grare-sim weights fetch|import``).

    Raises:
        ConfigError: unknown ``variant`` (lists the valid ones).
        DetectorError: the file does not exist (one line: file, page, the fetch and import commands).
        CheckpointError: the installed file differs from its record.
    """
    if variant not in weights.files:
        raise ConfigError(f"unknown {weights.detector} weights variant {variant!r}; valid choices: "
                          f"{', '.join(sorted(weights.files))}")
    fname = weights.files[variant]
    if checkpoint is not None:
        path = Path(checkpoint).expanduser()
        if not path.is_file():
            raise DetectorError(f"detector {weights.detector!r}: checkpoint {str(path)!r} does not exist (the "
                                f"published file is {fname}, from {weights.page})")
        return path
    path = weights_dir(weights.detector) / fname
    if not path.is_file():
        det = weights.detector
        opt = "" if variant == "realsense" else f" --variant {variant}"
        how = (f"run grare-sim weights fetch {det}{opt}, or download it by hand and" if official_url(det, variant)
               else f"download it by hand from {BY_HAND.get(det, weights.page)} and")
        raise DetectorError(f"detector {det!r} needs its published weights {fname} (from {weights.page}); {how} "
                            f"run grare-sim weights import FILE --detector {det}{opt}, or put it at {path}, or "
                            f"pass --detector-kwargs checkpoint=PATH")
    check_recorded(path, weights.detector, fname)
    return path


def load_published(path: str | os.PathLike, key: str = "model_state_dict") -> dict:
    """The state dict inside a published checkpoint (``{key: state_dict, ...}`` or a bare state dict).

    Loaded with ``weights_only=True`` on the CPU; a ``module.`` prefix (DataParallel) is stripped.

    Raises:
        CheckpointError: not a torch file, or no state dict inside.
    """
    import torch

    try:
        obj = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"{path} is corrupt or not a torch checkpoint file ({type(exc).__name__})") from exc
    state = obj.get(key, obj) if isinstance(obj, dict) else None
    if not isinstance(state, dict) or not state or not all(torch.is_tensor(v) for v in state.values()):
        found = sorted(map(str, obj))[:8] if isinstance(obj, dict) else type(obj).__name__
        raise CheckpointError(f"{path} holds no state dict under {key!r} (found: {found})")
    if all(k.startswith("module.") for k in state):
        state = {k[len("module."):]: v for k, v in state.items()}
    return state


Rename = Callable[[str], "str | None"]
Relayout = Callable[[str, "object", tuple], "object"]


def convert_state_dict(source: Mapping, target: Mapping, rename: Rename | Mapping[str, str] | None = None,
                       relayout: Relayout | None = None, what: str = "checkpoint") -> dict:
    """Map a published state dict onto ``target`` (our module's ``state_dict()``), strictly.

    Args:
        source: published name -> tensor.
        target: our name -> tensor (only names and shapes are read).
        rename: published name -> our name (a callable returning None for "no
            target", or a mapping; missing names map to themselves).
        relayout: ``(our name, tensor, target shape) -> tensor`` (e.g. a
            transpose or a squeeze); default: unchanged.
        what: how the error names the source.

    Returns:
        our name -> tensor, exactly the keys of ``target``, shapes equal.

    Raises:
        CheckpointError: a source tensor maps to no target, two map to one,
            a shape differs after relayout, or a target stays empty; the
            message lists the first five offenders of each kind.
    """
    if rename is None:
        fn = lambda k: k  # noqa: E731
    elif callable(rename):
        fn = rename
    else:
        fn = lambda k: rename.get(k, k)  # noqa: E731
    out: dict = {}
    unused, doubled, shapes = [], [], []
    for key, tensor in source.items():
        name = fn(key)
        if name is None or name not in target:
            unused.append(key if name is None or name == key else f"{key}->{name}")
            continue
        if name in out:
            doubled.append(f"{key}->{name}")
            continue
        want = tuple(target[name].shape)
        value: Any = relayout(name, tensor, want) if relayout is not None else tensor
        if tuple(value.shape) != want:
            shapes.append(f"{key} {tuple(tensor.shape)} vs {name} {want}")
            continue
        out[name] = value.to(dtype=target[name].dtype)
    missing = [k for k in target if k not in out]
    problems = []
    for label, items in (("unused source tensors", unused), ("mapped twice", doubled),
                         ("shape mismatches", shapes), ("unfilled targets", missing)):
        if items:
            more = f" (+{len(items) - 5} more)" if len(items) > 5 else ""
            problems.append(f"{len(items)} {label}: {', '.join(items[:5])}{more}")
    if problems:
        raise CheckpointError(f"{what} does not match the model layout: " + "; ".join(problems))
    return out


def random_state_dict(layout: Mapping[str, tuple], seed: int = 0) -> dict:
    """Seeded random tensors in a published layout (name -> shape), for parity tests and smoke runs.

    Same seed, same tensors (one ``torch.Generator``, names in the given
    order). Scaled so activations stay O(1) through deep stacks: weights
    ``N(0, 1/fan_in)``, biases ``0.1 N(0, 1)``; BatchNorm ``weight`` and
    ``running_var`` in [0.5, 1.5], ``running_mean`` ``0.1 N(0, 1)``,
    ``num_batches_tracked`` 0. A name is a BatchNorm's when a
    ``running_mean`` sits beside it.
    """
    import torch

    g = torch.Generator().manual_seed(int(seed))
    bn_prefixes = {k[: -len("running_mean")] for k in layout if k.endswith("running_mean")}
    out = {}
    for name, shape in layout.items():
        shape = tuple(int(s) for s in shape)
        prefix, leaf = name.rsplit(".", 1) if "." in name else ("", name)
        prefix = prefix + "." if prefix else ""
        if leaf == "num_batches_tracked":
            out[name] = torch.zeros(shape, dtype=torch.int64)
        elif prefix in bn_prefixes and leaf in ("weight", "running_var"):
            out[name] = 0.5 + torch.rand(shape, generator=g)
        elif prefix in bn_prefixes or leaf == "bias" or len(shape) < 2:
            out[name] = 0.1 * torch.randn(shape, generator=g)
        else:
            fan_in = max(1, int(np.prod(shape)) // shape[0])
            out[name] = torch.randn(shape, generator=g) / float(np.sqrt(fan_in))
    return out


def load_into(model, source: Mapping, rename=None, relayout=None, what: str = "checkpoint"):
    """:func:`convert_state_dict` then ``model.load_state_dict(..., strict=True)``; returns ``model``."""
    model.load_state_dict(convert_state_dict(source, model.state_dict(), rename, relayout, what), strict=True)
    return model
