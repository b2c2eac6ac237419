"""GraRe checkpoints (``policies/grare-<detector>.pt``) and their model cards.

A checkpoint is ``torch.save`` of :meth:`GraReModel.checkpoint_dict` with
``format_version`` (:data:`FORMAT_VERSION`) and a JSON-safe ``meta`` dict
(training summary, data, command). It is loaded with ``weights_only=True``
(no arbitrary pickles). Every failure to load — missing file, truncated or
garbage bytes, another format version, a state_dict that does not fit the
stored config — raises one :class:`~grare_sim.errors.CheckpointError` line
naming the file and the problem.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from grare_sim.errors import CheckpointError, GrareSimError
from grare_sim.paths import POLICIES, ROOT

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
    try:
        model = model.to(device)
    except Exception as exc:
        raise CheckpointError(f"GraRe checkpoint {path} cannot be moved to device {device!r}: {_line(exc)}") from None
    model.eval()
    return model, model.cfg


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
            "deviations": meta.get("deviations"), "config": ckpt.get("config"), "test_ap": meta.get("test_ap")}
    info.update(extra)
    return info


def _shown(path) -> str:
    """A checkpoint path as a card shows it: relative to the repository when inside it."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(path)


def _fmt(v, digits: int = 4) -> str:
    if v is None or v == "":
        return "(to be filled in)"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    if isinstance(v, (list, tuple)):
        return ", ".join(str(x) for x in v) if v else "(none)"
    return str(v)


def _ap_table(ap: dict, gap: dict | None = None) -> list[str]:
    """Markdown rows: one per split, AP [%] per order; with ``gap`` (``baseline``, ``order``,
    ``upper_bound``: order names) the share of the baseline-to-upper-bound gap that ``order`` closes.
    Names with ``@`` (an order at another setting, e.g. ``grare@0.5``) get a table of their own."""
    seen = list(dict.fromkeys(o for v in ap.values() for o in v))
    orders = [o for o in seen if "@" not in o]
    sweep = [o for o in seen if "@" in o]
    rows = _split_rows(ap, orders, gap)
    if sweep:
        rows += ["", "GraRe at other fusion weights (lambda; 0 is the detector's order):", ""]
        rows += _split_rows(ap, sweep)
    return rows


def _split_rows(ap: dict, orders: list, gap: dict | None = None) -> list[str]:
    head = ["split", *orders]
    roles = (gap or {}).get("baseline"), (gap or {}).get("order"), (gap or {}).get("upper_bound")
    show_gap = all(r in orders for r in roles)
    if show_gap:
        head.append("gap closed")
    rows = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    base, order, upper = roles
    for split, v in ap.items():
        cells = [split] + [_fmt(v.get(o), 2) for o in orders]
        if show_gap:
            span = v[upper] - v[base]
            cells.append(f"{100.0 * (v[order] - v[base]) / span:.1f} %" if span > 0 else "n/a")
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def _notes(path: Path) -> list[str]:
    """The hand-written ``## Notes`` section of an existing card (kept when the card is rewritten)."""
    if not path.is_file():
        return []
    lines = path.read_text().splitlines()
    if "## Notes" not in lines:
        return []
    out = []
    for line in lines[lines.index("## Notes") + 1:]:
        if line.startswith("## "):
            break
        out.append(line)
    while out and not out[0].strip():
        out.pop(0)
    while out and not out[-1].strip():
        out.pop()
    return out


def record_test_ap(checkpoint, test_ap: dict, command: str, gap: dict | None = None) -> Path:
    """Rewrite the model card beside ``checkpoint`` with measured test AP (split -> order -> AP %);
    ``gap`` names the orders of the gap-closed column (see :func:`_ap_table`)."""
    path = Path(checkpoint)
    return write_model_card(path.with_suffix(".md"), card_info(path, test_ap=test_ap, test_ap_command=command,
                                                               test_ap_gap=gap))


def write_model_card(path, info: dict) -> Path:
    """Markdown model card (``policies/grare-<detector>.md``) from a training ``info`` dict.

    Keys used (missing ones print "(to be filled in)"): detector, checkpoint, variant, recipe,
    seed, data_dir, suites, frames, scenes, train_frames, val_frames, train_scenes, val_scenes,
    train_candidates, val_candidates, epochs_run, best_epoch, best_val_loss (validation
    L_quality), best_val_total, train_seconds, parameters, device, test_ap (dict suite -> AP,
    dict suite -> order -> AP, or a number), test_ap_gap (see :func:`_ap_table`), test_ap_command,
    command, deviations (list of str), config (GraReConfig dict). A ``## Notes`` section already in the card is kept.
    """
    path = Path(path)
    g = info.get
    detector = g("detector", "?")
    ap = g("test_ap")
    per_order = isinstance(ap, dict) and ap and all(isinstance(v, dict) for v in ap.values())
    if per_order:
        ap_text = "see Test AP below"
    elif isinstance(ap, dict) and ap:
        ap_text = "; ".join(f"{k} {_fmt(v, 2)}" for k, v in ap.items())
    else:
        ap_text = _fmt(ap, 2)
    rows = [
        ("Detector (frozen)", detector),
        ("Checkpoint", g("checkpoint")),
        ("Variant", g("variant", "full")),
        ("Recipe", g("recipe")),
        ("Initialisation seed", g("seed")),
        ("Data directory", g("data_dir")),
        ("Suites", g("suites")),
        # datasets written before these options held pad labels and truth masks
        ("Training labels", g("labels") or "pad"),
        ("Training object masks", g("masks") or "truth"),
        ("Frames (train / val)", f"{_fmt(g('frames'))} ({_fmt(g('train_frames'))} / {_fmt(g('val_frames'))})"),
        ("Scenes (train / val)", f"{_fmt(g('scenes'))} ({_fmt(g('train_scenes'))} / {_fmt(g('val_scenes'))})"),
        ("Candidates (train / val)", f"{_fmt(g('train_candidates'))} / {_fmt(g('val_candidates'))}"),
        ("Epochs run (best epoch)", f"{_fmt(g('epochs_run'))} ({_fmt(g('best_epoch'))})"),
        ("Validation L_quality (best)", _fmt(g("best_val_loss"))),
        ("Validation total loss (best epoch)", _fmt(g("best_val_total"))),
        ("Training time [s]", _fmt(g("train_seconds"), 0)),
        ("Trainable parameters", _fmt(g("parameters"))),
        ("Training device", g("device")),
        ("Test AP", ap_text),
    ]
    lines = [f"# GraRe re-ranker for the `{detector}` detector", "",
             "Trained by `grare-sim train` (paper Table optimization_hparams: AdamW 2e-4, weight decay 1e-4, "
             "gradient clip 1.0, reduce-on-plateau 4 / 0.7 / 1e-5, scene-level 10 % validation split with seed 7, "
             "selection by validation L_quality).", "",
             "| Field | Value |", "| --- | --- |"]
    lines += [f"| {k} | {_fmt(v) if not isinstance(v, str) else v} |" for k, v in rows]
    if per_order:
        lines += ["", "## Test AP", ""] + _ap_table(ap, g("test_ap_gap"))
        if g("test_ap_command"):
            lines += ["", f"From `{g('test_ap_command')}`."]
    notes = _notes(path)
    if notes:
        lines += ["", "## Notes", "", *notes]
    lines += ["", "## Reproduce", "", "```sh", g("command") or "(to be filled in)", "```", "",
              "## Deviations from the paper", ""]
    lines += [f"- {d}" for d in (g("deviations") or ["(none recorded)"])]
    if g("config"):
        lines += ["", "## Config", "", "```json", json.dumps(g("config"), indent=1, sort_keys=True), "```"]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)
    return path
