"""Training-seed stability, as in the paper: test AP of one recipe trained with several seeds.

Reads the JSON of ``grare-sim eval --json`` for each seed's checkpoint (same detector, suites,
frames, evaluation seed, masks and fusion weight) and gives, per split and for the Average, every
seed's GraRe AP and AP[pad], their mean and sample standard deviation, and the same for the gain
over the detector order. :func:`card_section` is the model card's Markdown for it.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from grare_sim.errors import DataError

SECTION = "## Training-seed stability"
#: what must agree between the seeds' evaluations for their APs to be comparable
_SAME = ("detector", "seed", "labels", "masks", "lambda")


def load_eval(path) -> dict:
    """One ``grare-sim eval --json`` result (a DataError naming the file if it is not one)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DataError(f"{path}: not a readable grare-sim eval JSON ({exc})") from None
    if not isinstance(d, dict) or "suites" not in d or not d["suites"]:
        raise DataError(f"{path}: not a grare-sim eval JSON (no 'suites'; write one with grare-sim eval --json)")
    for s in d["suites"]:
        for o in ("detector", "grare"):
            if o not in s.get("orders", {}):
                raise DataError(f"{path}: split {s.get('suite')} has no {o!r} order "
                                f"(evaluate with --orders detector,grare)")
    return d


def stability(evals: dict) -> dict:
    """``{seed: eval JSON}`` -> ``{"seeds": [...], "rows": [{split, metric, per_seed, mean, sd}]}``.

    Rows per split and the Average (the mean over splits), for GraRe's AP and AP[pad] and for
    GraRe - detector in both.
    """
    if len(evals) < 2:
        raise DataError(f"training-seed stability needs at least two seeds' evaluations, got {len(evals)}")
    seeds = sorted(evals)
    ref = evals[seeds[0]]
    splits = [(s["suite"], s["frames"]) for s in ref["suites"]]
    for k in seeds[1:]:
        d = evals[k]
        diff = [f for f in _SAME if d.get(f) != ref.get(f)]
        if [(s["suite"], s["frames"]) for s in d["suites"]] != splits:
            diff.append("suites / frames")
        if diff:
            raise DataError(f"seed {k}'s evaluation differs from seed {seeds[0]}'s in {', '.join(diff)}: "
                            "evaluate every checkpoint with the same command")
    rows = []
    for metric in ("AP", "AP[pad]"):
        per_split: dict[str, tuple[list[float], ...]] = {}
        for i, (name, _) in enumerate(splits):
            grare = [float(evals[k]["suites"][i]["orders"]["grare"][metric]) for k in seeds]
            gain = [float(evals[k]["suites"][i]["orders"]["grare"][metric])
                    - float(evals[k]["suites"][i]["orders"]["detector"][metric]) for k in seeds]
            per_split[name] = (grare, gain)
        names = list(per_split) + (["Average"] if len(splits) > 1 else [])
        if len(splits) > 1:
            per_split["Average"] = tuple([sum(per_split[n][j][i] for n, _ in splits) / len(splits)
                                          for i in range(len(seeds))] for j in (0, 1))
        for name in names:
            for what, xs in zip(("GraRe", "GraRe - detector"), per_split[name]):
                m, sd = statistics.fmean(xs), statistics.stdev(xs)
                rows.append({"split": name, "metric": metric, "what": what, "per_seed": xs, "mean": m, "sd": sd})
    return {"seeds": seeds, "rows": rows}


def table(st: dict) -> str:
    """Markdown table of :func:`stability`'s rows."""
    seeds = st["seeds"]
    head = "| split | metric | " + " | ".join(f"seed {k}" for k in seeds) + " | mean +- SD |"
    lines = [head, "|" + " --- |" * (len(seeds) + 3)]
    for r in st["rows"]:
        vals = " | ".join(f"{x:.2f}" for x in r["per_seed"])
        lines.append(f"| {r['split']} | {r['what']} {r['metric']} | {vals} | {r['mean']:.2f} +- {r['sd']:.2f} |")
    return "\n".join(lines)


def card_section(st: dict, command: str) -> str:
    """The model card's section: the table and the commands that made it."""
    n = len(st["seeds"])
    return (f"{SECTION}\n\nThe same recipe and data trained with {n} initialisation seeds "
            f"({', '.join(map(str, st['seeds']))}); test AP of each checkpoint, the mean and the sample "
            f"standard deviation over seeds.\n\n{table(st)}\n\nFrom {command}\n")


def write_card_section(card: Path, section: str) -> None:
    """Put ``section`` into the model card ``card``: in place of an earlier one, else before Reproduce."""
    text = card.read_text()
    if SECTION in text:
        a = text.index(SECTION)
        b = text.find("\n## ", a + len(SECTION))
        text = text[:a] + section + ("\n" + text[b + 1:] if b >= 0 else "")
    elif "\n## Reproduce" in text:
        a = text.index("\n## Reproduce") + 1
        text = text[:a] + section + "\n" + text[a:]
    else:
        text = text.rstrip("\n") + "\n\n" + section
    card.write_text(text)
