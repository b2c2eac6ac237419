"""GraRe model cards: the Markdown beside a checkpoint (``policies/grare-<detector>.md``).

:func:`write_model_card` renders an ``info`` dict (built from a checkpoint's
meta by :func:`grare_sim.rerank.checkpoint.card_info`); a hand-written
``## Notes`` section already in the card is kept.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import cast

__all__ = ["write_model_card"]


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
        lines += ["", "## Test AP", ""] + _ap_table(cast(dict, ap), g("test_ap_gap"))  # per_order: a dict
        if g("test_ap_command"):
            lines += ["", f"From `{g('test_ap_command')}`."]
    notes = _notes(path)
    if notes:
        lines += ["", "## Notes", "", *notes]
    lines += ["", "## Reproduce", "", "```sh", g("command") or "(to be filled in)", "```", "",
              "## Deviations from the paper", ""]
    lines += [f"- {d}" for d in (g("deviations") or ["(none recorded)"])]
    from grare_sim.environment import environment

    lines += ["", "## Environment", "",
              "What the weights were trained with, and what this card's figures were measured with "
              "(`grare_sim.environment`):", "", "```json",
              json.dumps({"training": g("environment") or "(not recorded)", "card": environment()}, indent=1,
                         sort_keys=True), "```"]
    if g("config"):
        lines += ["", "## Config", "", "```json", json.dumps(g("config"), indent=1, sort_keys=True), "```"]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)
    return path
