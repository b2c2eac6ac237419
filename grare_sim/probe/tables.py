"""The probe's tables: calibration, ROC AUC and physics AP per label mode, and their text."""

from __future__ import annotations

from typing import Any

import numpy as np

from grare_sim.probe.physics import OUTCOMES
from grare_sim.probe.sample import LABEL_CLASSES, PROBE_ORDERS, label_score, probe_frames


def weighted_auc(score, positive, weight) -> float:
    """ROC AUC (ties count half) with each sample counted ``weight`` times; nan without both classes."""
    score, pos, w = np.asarray(score, float), np.asarray(positive, bool), np.asarray(weight, float)
    P, N = w[pos].sum(), w[~pos].sum()
    if P == 0 or N == 0:
        return float("nan")
    levels, inv = np.unique(score, return_inverse=True)
    p = np.bincount(inv, w * pos, minlength=len(levels))
    n = np.bincount(inv, w * ~pos, minlength=len(levels))
    below = np.concatenate([[0.0], np.cumsum(n)[:-1]])
    return float((p * (below + 0.5 * n)).sum() / (P * N))


def _complete_frames(records: list, selection=None) -> tuple[list, dict]:
    """Frame records (of ``selection``, a set of (suite, frame), when given) whose sampled grasps are all
    probed, and the grasp records by key."""
    grasps = {(r["suite"], r["frame"], r["candidate"]): r for r in records if r.get("kind") == "grasp"}
    frames = [r for r in records if r.get("kind") == "frame"
              and (selection is None or (r["suite"], r["frame"]) in selection)
              and all((r["suite"], r["frame"], int(c)) in grasps for c in r["weights"])]
    return frames, grasps


def selection(suites: list, frames: int) -> set:
    """The (suite, frame) keys a probe of ``frames`` frames per suite covers (:func:`probe_frames`)."""
    from grare_sim.sim.suites import load_suite

    return {(s, f) for s in suites for f in probe_frames(load_suite(s).num_scenes, frames)}


def summarise(records: list, top_k: int | None = None, selection=None) -> dict:
    """Calibration, AUC and physics AP per suite (and pooled) from a result file's records (the frames
    of ``selection``, a set of (suite, frame), when given)."""
    from grare_sim.labels import LABEL_MODES

    cfg: dict = next((r for r in records if r.get("kind") == "config"), {})
    top_k = int(top_k or cfg.get("top_k", 50))
    frames, grasps = _complete_frames(records, selection)
    suites = sorted({f["suite"] for f in frames})
    out: dict[str, Any] = {"top_k": top_k, "suites": {}}
    for suite in suites + (["all"] if len(suites) > 1 else []):
        fr = [f for f in frames if suite in ("all", f["suite"])]
        recs = [grasps[(f["suite"], f["frame"], int(c))] for f in fr for c in f["weights"]]
        reach = [r for r in recs if r["outcome"] != "unreachable"]
        s: dict[str, Any]
        s = {"frames": len(fr), "grasps": len(recs), "unreachable": len(recs) - len(reach),
             "scenes": {d: sorted(f["scene"] for f in fr if f.get("difficulty") == d)
                        for d in ("easy", "medium", "hard")},
             "outcomes": {o: sum(r["outcome"] == o for r in recs) for o in OUTCOMES},
             "cpu_s_per_grasp": float(np.mean([r["cpu_s"] for r in recs])) if recs else float("nan"),
             "calibration": {}, "auc": {}, "physics_ap": {}}
        succ = np.array([r["success"] for r in reach], bool)
        w = np.array([r["weight"] for r in reach], float)
        for mode in LABEL_MODES:
            cls = [r["labels"][mode]["class"] for r in reach]
            table = {}
            for c in LABEL_CLASSES:
                m = np.array([x == c for x in cls], bool)
                table[c] = {"n": int(m.sum()), "held": int(succ[m].sum()),
                            "rate": float((w[m] * succ[m]).sum() / w[m].sum() * 100.0) if m.any() else float("nan")}
            s["calibration"][mode] = table
            s["auc"][mode] = weighted_auc([label_score(c) for c in cls], succ, w)
        for order in PROBE_ORDERS:
            aps = []
            for f in fr:
                ranked = f["ranked"].get(order, [])[:top_k]
                hit = np.cumsum([grasps[(f["suite"], f["frame"], int(c))]["success"] for c in ranked]) \
                    if ranked else np.zeros(0)
                hits = np.concatenate([hit, np.full(top_k - len(hit), hit[-1] if len(hit) else 0)])
                aps.append(float((hits / np.arange(1, top_k + 1)).mean() * 100.0))
            s["physics_ap"][order] = float(np.mean(aps)) if aps else float("nan")
        s["held_rate_all"] = float((w * succ).sum() / w.sum() * 100.0) if len(w) else float("nan")
        s["auc_pad_minus_graspnet"] = _auc_difference(fr, grasps)
        out["suites"][suite] = s
    return out


AUC_BOOTSTRAP = 1000  # frame resamples of the AUC difference's interval


def _auc_difference(frames: list, grasps: dict, seed: int = 0) -> dict:
    """pad minus graspnet ROC AUC and its 95 % interval from a seeded bootstrap over frames (paired: both
    modes score the same resampled grasps)."""
    per = []
    for f in frames:
        rs = [grasps[(f["suite"], f["frame"], int(c))] for c in f["weights"]]
        rs = [r for r in rs if r["outcome"] != "unreachable"]
        per.append((np.array([label_score(r["labels"]["pad"]["class"]) for r in rs]),
                    np.array([label_score(r["labels"]["graspnet"]["class"]) for r in rs]),
                    np.array([r["success"] for r in rs], bool), np.array([r["weight"] for r in rs], float)))
    if not per:
        return {"diff": float("nan"), "low": float("nan"), "high": float("nan")}

    def diff(idx):
        cat = [np.concatenate([per[i][k] for i in idx]) for k in range(4)]
        return weighted_auc(cat[0], cat[2], cat[3]) - weighted_auc(cat[1], cat[2], cat[3])

    rng = np.random.default_rng(seed)
    boot = [diff(rng.integers(0, len(per), len(per))) for _ in range(AUC_BOOTSTRAP)]
    low, high = np.nanpercentile(boot, [2.5, 97.5])
    return {"diff": float(diff(range(len(per)))), "low": float(low), "high": float(high)}


def format_summary(summ: dict) -> str:
    """The probe's tables as text."""
    from grare_sim.labels import LABEL_MODES

    lines = []
    for suite, s in summ["suites"].items():
        lines.append(f"== probe {suite}: {s['frames']} frames, {s['grasps']} grasps executed in physics "
                     f"({s['unreachable']} unreachable, left out of calibration and AUC), "
                     f"{s['cpu_s_per_grasp']:.3f} CPU s per grasp")
        lines.append("   scenes: " + "; ".join(f"{d} {', '.join(map(str, v))}" for d, v in s["scenes"].items() if v))
        lines.append("   outcomes: " + ", ".join(f"{o} {n}" for o, n in s["outcomes"].items() if n))
        lines.append("   held after lift + 2 s hold, % (weighted to all candidates; n probed, held):")
        lines.append("   label class    " + "".join(f"{m:>22}" for m in LABEL_MODES))
        for c in LABEL_CLASSES:
            cells = []
            for m in LABEL_MODES:
                t = s["calibration"][m][c]
                cells.append(f"{t['rate']:6.1f} ({t['n']:4d}, {t['held']:4d})" if t["n"]
                             else f"{'-':>6} ({0:4d}, {0:4d})")
            lines.append(f"   {c:<15}" + "".join(f"{x:>22}" for x in cells))
        lines.append(f"   all reachable  {s['held_rate_all']:6.1f}")
        lines.append("   ROC AUC of the label for physical success (1/mu; no finite mu 0; collision, empty lowest): "
                     + ", ".join(f"{m} {s['auc'][m]:.3f}" for m in LABEL_MODES))
        d = s["auc_pad_minus_graspnet"]
        lines.append(f"   AUC pad - graspnet: {d['diff']:+.3f} (95 % interval, {AUC_BOOTSTRAP} frame resamples: "
                     f"{d['low']:+.3f} to {d['high']:+.3f})")
        lines.append(f"   physics AP (AP arithmetic over the first {summ['top_k']} ranks, success = held): "
                     + ", ".join(f"{o} {v:.2f}" for o, v in s["physics_ap"].items()))
    lines.append("sample: every candidate in each order's first top_k AP ranks (census: physics AP exact) plus a "
                 "seeded draw of the rest stratified by the joint (graspnet, pad) label class; rates and AUC "
                 "weight each drawn grasp by its stratum size / draws")
    return "\n".join(lines)
