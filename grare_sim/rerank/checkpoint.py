"""GraRe checkpoints (``policies/grare-<detector>.pt``) and their model cards.

A checkpoint is ``torch.save`` of :meth:`GraReModel.checkpoint_dict` with
``format_version`` (:data:`FORMAT_VERSION`) and a JSON-safe ``meta`` dict
(training summary, data, command). It is loaded with ``weights_only=True``
(no arbitrary pickles). Every failure to load — missing file, truncated or
garbage bytes, another format version, a state_dict that does not fit the
stored config — raises one :class:`~grare_sim.errors.CheckpointError` line
naming the file and the problem.

Model cards: :func:`card_info` rebuilds a card's fields from a checkpoint's
meta and :func:`record_test_ap` rewrites the card with measured AP; the
Markdown itself is rendered by :mod:`grare_sim.rerank.card`
(``write_model_card`` stays importable from here).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from grare_sim.errors import CheckpointError, GrareSimError
from grare_sim.paths import POLICIES, ROOT
from grare_sim.rerank.card import write_model_card

__all__ = ["FORMAT_VERSION", "save_checkpoint", "load_checkpoint", "checkpoint_meta", "default_checkpoint",
           "train_command", "write_model_card", "card_info", "record_test_ap"]

#: Format version of the checkpoint file; bump on incompatible change.
FORMAT_VERSION = 1


def _line(text) -> str:
    return " ".join(str(text).split())


def _json_safe(meta: dict) -> dict:
    """Plain JSON types only (``weights_only`` loading accepts nothing else)."""
    import numpy as np

    def default(o):
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, (np.ndarray, tuple, set)):
            return list(o.tolist() if isinstance(o, np.ndarray) else o)
        return str(o)

    return json.loads(json.dumps(meta or {}, default=default))


def save_checkpoint(path, model, meta: dict | None = None) -> Path:
    """Write ``model`` (+ ``meta``) to ``path`` atomically (temporary file, then ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    ckpt = model.checkpoint_dict(format_version=FORMAT_VERSION, meta=_json_safe(meta or {}))
    ckpt["state_dict"] = state
    atomic_torch_save(ckpt, path)
    return path


def atomic_torch_save(obj, path) -> None:
    """``torch.save`` to a temporary name beside ``path``, then ``os.replace``: a kill leaves the old file."""
    import torch

    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _read(path) -> dict:
    import torch

    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"GraRe checkpoint {path} is a folder, not a file; pass a .pt file written by "
                              f"grare-sim train (e.g. {path / 'grare-antipodal.pt'})")
    if not path.is_file():
        raise CheckpointError(f"GraRe checkpoint {path} does not exist")
    with open(path, "rb") as fh:
        head = fh.read(8)
    if not head.startswith((b"PK", b"\x80")):  # torch's zip archive, or a legacy pickle
        raise CheckpointError(f"GraRe checkpoint {path} is corrupt or not a torch checkpoint file (it starts with "
                              f"{head!r}, not a zip archive); pass a .pt file written by grare-sim train")
    try:
        ckpt = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # truncated zip, random bytes, pickles with disallowed globals
        first = _line(str(exc).splitlines()[0] if str(exc) else "")
        raise CheckpointError(f"GraRe checkpoint {path} is corrupt or not a torch checkpoint "
                              f"({type(exc).__name__}: {first[:200]})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != "grare-model":
        raise CheckpointError(f"GraRe checkpoint {path} is not a GraRe checkpoint (format "
                              f"{ckpt.get('format') if isinstance(ckpt, dict) else type(ckpt).__name__!r}); "
                              f"valid choices: grare-model")
    version = ckpt.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(f"GraRe checkpoint {path} has format version {version!r}; valid choices: "
                              f"{FORMAT_VERSION} (retrain it with grare-sim train)")
    for key in ("config", "state_dict"):
        if not isinstance(ckpt.get(key), dict):
            raise CheckpointError(f"GraRe checkpoint {path} lacks its {key!r} dict")
    return ckpt


def load_checkpoint(path, device: str = "cpu"):
    """``(model, cfg)`` from a checkpoint; the model is on ``device`` in eval mode.

    Raises:
        CheckpointError: one line naming the file and the problem.
    """
    from grare_sim.rerank.model import GraReModel

    ckpt = _read(path)
    try:
        model = GraReModel.from_checkpoint_dict(ckpt)
    except CheckpointError as exc:
        raise CheckpointError(f"GraRe checkpoint {path}: {_line(exc)}") from None
    except (GrareSimError, TypeError, ValueError, KeyError) as exc:  # config values the dataclass rejects
        raise CheckpointError(f"GraRe checkpoint {path} has an invalid config: {_line(exc)}") from None
    _finite_weights(path, model)
    try:
        model = model.to(device)
    except Exception as exc:
        raise CheckpointError(f"GraRe checkpoint {path} cannot be moved to device {device!r}: {_line(exc)}") from None
    model.eval()
    return model, model.cfg


def _finite_weights(path, model) -> None:
    """Non-finite weights score every candidate NaN: refuse them at load, before any work starts."""
    import torch

    for name, t in model.state_dict().items():
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            n = int((~torch.isfinite(t)).sum())
            raise CheckpointError(f"GraRe checkpoint {path} holds {n} non-finite value(s) in {name} (a diverged "
                                  f"training run?); retrain it or pass another checkpoint")


def checkpoint_meta(path) -> dict:
    """The ``meta`` dict stored with a checkpoint (checked like :func:`load_checkpoint`)."""
    return dict(_read(path).get("meta") or {})


def train_command(detector: str) -> str:
    """The commands that (re)build the shipped checkpoint of ``detector`` (fast recipe)."""
    from grare_sim.rerank.recipes import RECIPES

    r = RECIPES["fast"]
    data = f"data/{detector}-train"
    return (f"grare-sim dataset --detector {detector} --suite train --frames {r.frames} --out {data} && "
            f"grare-sim train --data {data} --out policies/grare-{detector}.pt --recipe fast")


def default_checkpoint(detector: str) -> Path:
    """``policies/grare-<detector>.pt``; a CheckpointError saying how to train it when missing."""
    path = POLICIES / f"grare-{detector}.pt"
    if not path.is_file():
        raise CheckpointError(f"no GraRe checkpoint for detector {detector!r} at {path}; train it with: "
                              f"{train_command(detector)} (or pass --checkpoint)")
    return path


def card_info(path, **extra) -> dict:
    """Model-card ``info`` rebuilt from a checkpoint's meta (plus ``extra``, e.g. ``test_ap={...}``).

    ``grare-sim eval --card`` fills in the measured test AP through :func:`record_test_ap`.
    """
    ckpt = _read(path)
    meta = dict(ckpt.get("meta") or {})
    ds = meta.get("dataset") or {}
    recipe = meta.get("recipe") or {}
    info = {**ds, "checkpoint": _shown(path), "variant": meta.get("variant", "full"),
            "recipe": recipe.get("name") if isinstance(recipe, dict) else recipe, "seed": meta.get("seed"),
            "data_dir": meta.get("data_dir"), "epochs_run": meta.get("epochs_run", len(meta.get("history", []))),
            "best_epoch": meta.get("epoch"), "best_val_loss": meta.get("best_val_loss"),
            "best_val_total": meta.get("best_val_total"), "train_seconds": meta.get("train_seconds"),
            "parameters": meta.get("parameters"), "device": meta.get("device"), "command": meta.get("command"),
            "deviations": meta.get("deviations"), "config": ckpt.get("config"), "test_ap": meta.get("test_ap"),
            "environment": meta.get("environment")}
    info.update(extra)
    return info


def _shown(path) -> str:
    """A checkpoint path as a card shows it: relative to the repository when inside it."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(path)


def record_test_ap(checkpoint, test_ap: dict, command: str, gap: dict | None = None) -> Path:
    """Rewrite the model card beside ``checkpoint`` with measured test AP (split -> order -> AP %);
    ``gap`` names the orders of the gap-closed column (see :func:`grare_sim.rerank.card._ap_table`)."""
    path = Path(checkpoint)
    return write_model_card(path.with_suffix(".md"), card_info(path, test_ap=test_ap, test_ap_command=command,
                                                               test_ap_gap=gap))
