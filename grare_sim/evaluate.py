"""``grare-sim eval``: the paper's offline ranking metrics for orderings of frozen-detector candidates."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from grare_sim.metrics import offline as M
from grare_sim.orders.base import BASELINE

DS_KS = (1, 5, 10, 50)
TOPK = (1, 50)
CURVE_KS = tuple(range(1, 51))  # K of the stored DS@K and top-K curves (the figures' ranking analysis)


#: Label mode of the default oracle and DS@K / top-K: the official evaluator's, so that every
#: figure of a table rests on the labels behind its AP.
DEFAULT_LABELS = "graspnet"


def order_scores(name: str, policy, lf, labels=None) -> np.ndarray:
    """``policy``'s scores of a labelled frame's candidates; a privileged policy gets ``labels``
    (the frame's own when None)."""
    if getattr(policy, "privileged", False):
        return policy.score(lf.frame, lf.candidates, lf.labels if labels is None else labels)
    return policy.score(lf.frame, lf.candidates, None)


def upper_bound(orders) -> str | None:
    """The first order (of a name -> policy dict) that declares itself the upper bound of the gap."""
    return next((n for n, p in orders.items() if getattr(p, "upper_bound", False)), None)


#: A frame whose AP moves by more than this under the noise floor's perturbations is flagged unstable [points].
UNSTABLE_POINTS = 10.0


def _order_row(prec, prec_pad, fr, order_time, segment_time, frame_ap, frame_ap_pad, ap_variants) -> dict:
    """One order's figures from its per-frame precisions, ranked successes, timings and APs."""
    summ = M.ap_summary(prec)
    summ_pad = M.ap_summary(prec_pad)
    row = {"AP": summ["AP"], "AP[pad]": summ_pad["AP"], "AP@0.4": summ["AP@0.4"], "AP@0.8": summ["AP@0.8"],
           "AP@mu": {k: v for k, v in summ.items() if k.startswith("AP@")},
           "AP[pad]@mu": {k: v for k, v in summ_pad.items() if k.startswith("AP@")},
           "order_seconds_per_frame": float(np.mean(order_time))}
    if segment_time:
        row["segment_seconds_per_frame"] = float(np.mean(segment_time))
    for k in DS_KS:
        row[f"DS@{k}"] = float(np.mean([M.discounted_success_at_k(f, k) for f in fr]))
    for k in TOPK:
        row[f"Top{k}"] = M.topk_frame_success(fr, k)
    # per-K curves and per-frame AP (paired with frame_scenes) for the figures and paired statistics
    row["DS@K"] = [float(np.mean([M.discounted_success_at_k(f, k) for f in fr])) for k in CURVE_KS]
    row["TopK"] = [M.topk_frame_success(fr, k) for k in CURVE_KS]
    row["AP_frames"] = [float(a) for a in frame_ap]
    row["AP[pad]_frames"] = [float(a) for a in frame_ap_pad]
    row.update(noise_floor(frame_ap, ap_variants))
    row["DS1_frames"] = [float(M.discounted_success_at_k(f, 1)) for f in fr]
    row["Top1_frames"] = [float(bool(f[0])) if len(f) else 0.0 for f in fr]
    row["_top1"] = np.array([bool(f[0]) if len(f) else False for f in fr])
    return row


def evaluate_suite(suite: str, detector, orders: dict, frames: int, seed: int, progress: bool = True,
                   labels: str = DEFAULT_LABELS, noise_variants: int | None = None) -> dict:
    """Per-order figures over ``frames`` frames of ``suite``.

    ``AP`` (and AP@mu) uses the ``graspnet`` labels (the official evaluator's), ``AP[pad]`` the 2F-85
    pad labels; the oracle, DS@K, top-K and transitions use the ``labels`` mode.

    Args:
        orders: name -> ordering policy (``score(frame, cands, labels)``).
        labels: label mode of the oracle and the success metrics (``graspnet`` or ``pad``).
        noise_variants: perturbed relabellings per frame for the AP's noise floor
            (:mod:`grare_sim.labels.graspnet_noise`; None: its default, 0: none).
    """
    from tqdm import tqdm

    from grare_sim.labelled_frames import FrameSource, frame_slots
    from grare_sim.labels import check_label_mode
    from grare_sim.labels import graspnet_noise as N

    check_label_mode(labels)
    variants = N.perturbations(N.NOISE_VARIANTS if noise_variants is None else noise_variants, seed)
    src = FrameSource(suite, seed, detector, label_modes=("graspnet", "pad"))
    slots = sorted(frame_slots(src.suite.num_scenes, frames))
    prec: dict[str, list] = {o: [] for o in orders}
    frame_ap: dict[str, list] = {o: [] for o in orders}
    prec_pad: dict[str, list] = {o: [] for o in orders}
    ap_variants: dict[str, list] = {o: [] for o in orders}  # per frame: the AP under each perturbation
    frame_ap_pad: dict[str, list] = {o: [] for o in orders}
    t_label_pad = []
    ranked_success: dict[str, list] = {o: [] for o in orders}
    order_time: dict[str, list] = {o: [] for o in orders}
    segment_time: dict[str, list] = {o: [] for o in orders}
    n_cands, t_label, t_detect = [], [], []
    for index, view in tqdm(slots, desc=f"eval {suite}", disable=not progress, unit="frame"):
        lf = src.get(index, view)
        n_cands.append(len(lf.candidates))
        t_label.append(lf.timings["label"])
        t_label_pad.append(lf.timings["label_pad"])
        t_detect.append(lf.timings["detect"])
        modes = lf.label_modes
        assert modes is not None  # FrameSource.get labels every mode it was asked for
        chosen = modes[labels]
        noisy = N.perturbed_labels(lf.candidates, src.scene, src._data, lf.frame.T_world_cam, variants) \
            if variants and len(lf.candidates) else []
        for name, policy in orders.items():
            t = time.perf_counter()
            s = order_scores(name, policy, lf, chosen) if len(lf.candidates) else np.zeros(0)
            order_time[name].append(time.perf_counter() - t)  # GraRe's includes its segmentation
            seg = getattr(policy, "timings", {}).get("segment") if len(lf.candidates) else None
            if seg is not None:
                segment_time[name].append(float(seg))
            # graspnet labels carry the evaluator's nearest-model-point object of every grasp
            res = M.graspnet_ap_frame(lf.candidates, s, modes["graspnet"])
            prec[name].append(res["precision"])
            frame_ap[name].append(res["AP"])
            ap_variants[name].append([M.graspnet_ap_frame(lf.candidates, s, lab)["AP"] for lab in noisy]
                                     if noisy else [res["AP"]] * len(variants))
            res = M.graspnet_ap_frame(lf.candidates, s, modes["pad"], object_points=lf.object_points)
            prec_pad[name].append(res["precision"])
            frame_ap_pad[name].append(res["AP"])
            ranked_success[name].append(M.success_in_order(chosen, s))
    src.close()
    out: dict[str, Any] = {"suite": suite, "frames": len(slots), "candidates_per_frame": float(np.mean(n_cands)),
           "label_seconds_per_frame": float(np.mean(t_label)),
           "label_pad_seconds_per_frame": float(np.mean(t_label_pad)),
           "detect_seconds_per_frame": float(np.mean(t_detect)),
           "labels": labels, "label_modes": {"AP": "graspnet", "AP[pad]": "pad", "oracle": labels,
                                             "DS@K": labels, "TopK": labels, "top1_vs_detector": labels},
           "frame_scenes": [int(index) for index, _ in slots], "orders": {},
           "noise_floor": {"variants": variants, "unstable_points": UNSTABLE_POINTS,
                           "perturbations": "SDF grid shifted by up to half a cell per axis, surface re-sampled "
                                            "with another seed, poses rounded to float32"}}
    masks = sorted({p.masks for p in orders.values() if getattr(p, "masks", None)})
    if masks:
        out["masks"] = ",".join(masks)  # GraRe's object masks: own or truth
    for name in orders:
        out["orders"][name] = _order_row(prec[name], prec_pad[name], ranked_success[name], order_time[name],
                                         segment_time[name], frame_ap[name], frame_ap_pad[name], ap_variants[name])
    base = out["orders"].get(BASELINE)
    for name, row in out["orders"].items():
        if base is not None and name != BASELINE:
            row["top1_vs_detector"] = M.top1_transitions(base["_top1"], row["_top1"])
    for row in out["orders"].values():
        row.pop("_top1")
    upper = upper_bound(orders)
    if BASELINE in orders and upper is not None:
        for name, row in out["orders"].items():
            if name not in (BASELINE, upper):
                row["gap_closed"] = M.gap_closed(row["AP"], out["orders"][BASELINE]["AP"],
                                                 out["orders"][upper]["AP"])
    out["paired"] = paired_offline([out], seed=seed)
    return out


# (metric, per-frame key, scale to percentage points): per-frame AP and DS@1 are stored in percent
PAIRED_METRICS = (("AP", "AP_frames", 1.0), ("DS@1", "DS1_frames", 1.0), ("Top1", "Top1_frames", 100.0))


def noise_floor(frame_ap, variant_ap) -> dict:
    """An order's AP noise floor from its per-frame AP and per-frame AP under each perturbation."""
    from grare_sim.labels.graspnet_noise import spread

    per = [spread([a, *v]) for a, v in zip(frame_ap, variant_ap)]
    suite = [float(np.mean(frame_ap))] + ([float(np.mean(col)) for col in np.asarray(variant_ap).T]
                                          if len(variant_ap) and len(variant_ap[0]) else [])
    return {"AP_floor": spread(suite),  # spread of the suite's AP itself
            "AP_floor_frames": per, "AP_variants_frames": [[float(x) for x in v] for v in variant_ap],
            "AP_floor_frame_mean": float(np.mean(per)) if per else 0.0,
            "unstable_frames": int(sum(p > UNSTABLE_POINTS for p in per))}


def paired_with_floor(units, resamples: int = 10_000, seed: int = 0, level: float = 0.95) -> dict:
    """Paired bootstrap over units whose difference is known only up to the noise floor.

    ``units``: (n, V + 1) per-unit differences, column 0 unperturbed, the others under each
    perturbation. Each resample draws units with replacement and, per unit, one of its columns, so
    the interval widens by what the evaluator's inputs leave open. Adds ``floor`` (mean per-unit
    spread of the difference) and ``beyond_floor`` (share of units whose unperturbed difference
    exceeds its spread).
    """
    from grare_sim.metrics.stats import paired_bootstrap

    d = np.asarray(units, dtype=np.float64)
    out = paired_bootstrap(d[:, 0] if d.size else [], resamples=resamples, seed=seed, level=level)
    if d.ndim != 2 or d.shape[1] < 2 or len(d) == 0:
        return out
    rng = np.random.default_rng(seed)
    n = len(d)
    rows = rng.integers(0, n, size=(int(resamples), n))
    cols = rng.integers(0, d.shape[1], size=(int(resamples), n))
    means = d[rows, cols].mean(axis=1)
    alpha = (1.0 - float(level)) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    spread = d.max(axis=1) - d.min(axis=1)
    if np.ptp(d) == 0:
        low = high = float(d[0, 0])
    return dict(out, low=float(low), high=float(high), significant=bool(low > 0 or high < 0),
                floor=float(spread.mean()), beyond_floor=float(np.mean(np.abs(d[:, 0]) > spread)))


def paired_offline(results: list, seed: int = 0) -> dict:
    """Each order against the detector order, paired by scene (frames of a scene averaged first, as the
    paper's scene bootstrap): the difference of AP, DS@1 and top-1 success with its 95 % interval.
    The AP's interval accounts for its noise floor (:func:`paired_with_floor`). Several suites pool
    their scenes."""
    from grare_sim.metrics.stats import paired_bootstrap

    first = results[0]["orders"]
    if BASELINE not in first:
        return {}
    out: dict = {"units": 0}
    for name in first:
        if name == BASELINE:
            continue
        out[name] = {}
        for metric, key, scale in PAIRED_METRICS:
            diffs = []
            for r in results:
                det, row = r["orders"][BASELINE].get(key), r["orders"][name].get(key)
                if det is None or row is None:
                    continue
                var_d, var_o = (r["orders"][n].get("AP_variants_frames") for n in (BASELINE, name))
                if key == "AP_frames" and var_d and var_o and len(var_d[0]):  # columns: unperturbed, variants
                    det = [[a, *v] for a, v in zip(det, var_d)]
                    row = [[a, *v] for a, v in zip(row, var_o)]
                by: dict = {}
                for sc, a, b in zip(r["frame_scenes"], det, row):
                    by.setdefault(sc, []).append(scale * (np.asarray(b, float) - np.asarray(a, float)))
                diffs += [np.mean(v, axis=0) for v in by.values()]
            if diffs and np.ndim(diffs[0]) == 1:
                out[name][metric] = paired_with_floor(np.stack(diffs), seed=seed)
            else:
                out[name][metric] = paired_bootstrap([float(x) for x in diffs], seed=seed)
            out["units"] = len(diffs)
    return out


def format_paired(paired: dict | None, where: str) -> list:
    from grare_sim.metrics.stats import format_interval

    if not paired or not paired.get("units"):
        return []
    lines = [f"paired against the detector order over {paired['units']} scenes ({where}; 10,000 resamples)"]
    for name, ms in paired.items():
        if isinstance(ms, dict):
            for metric, _, _ in PAIRED_METRICS:
                res = ms[metric]
                floor = (f"; noise floor {res['floor']:.2f} pts per scene, exceeded by "
                         f"{100 * res['beyond_floor']:.0f} % of the scenes") if "floor" in res else ""
                lines.append(f"  {name:<12}{metric:<6}{format_interval(res, ' pts')}{floor}")
    return lines


def format_table(result: dict) -> str:
    cols = ["AP", "AP[pad]", "AP@0.4", "AP@0.8", "DS@1", "DS@5", "DS@10", "DS@50", "Top1", "Top50"]
    floor = any("AP_floor" in row for row in result["orders"].values())
    head = (f"{'order':<12}" + "".join(f"{c:>8}" for c in cols[:1]) + (f"{'+-floor':>8}{'unst':>5}" if floor else "")
            + "".join(f"{c:>8}" for c in cols[1:]) + f"{'gap%':>8}{'F->S':>7}{'S->F':>7}")
    lines = [f"suite {result['suite']}: {result['frames']} frames, {result['candidates_per_frame']:.0f} candidates"
             f"/frame, label {result['label_seconds_per_frame'] * 1e3:.0f} ms/frame (pad"
             f" {result.get('label_pad_seconds_per_frame', 0) * 1e3:.0f}),"
             f" detect {result['detect_seconds_per_frame'] * 1e3:.0f} ms/frame",
             f"AP: graspnet labels (official evaluator), AP[pad]: 2F-85 pad labels;"
             f" oracle, DS@K, top-K and F->S / S->F: {result.get('labels', 'pad')} labels"
             + (f"; GraRe masks: {result['masks']}" if result.get("masks") else "")]
    if floor:
        nv = len(result.get("noise_floor", {}).get("variants", []))
        lines.append(f"+-floor: spread of AP over {nv} perturbed relabellings (SDF grid offset, surface re-sampled,"
                     f" float32 poses); unst: frames whose AP moves by more than {UNSTABLE_POINTS:g} points")
    lines += [head, "-" * len(head)]
    for name, row in result["orders"].items():
        gap = row.get("gap_closed")
        tr = row.get("top1_vs_detector", {})
        lines.append(f"{name:<12}" + f"{row['AP']:8.2f}"
                     + (f"{row.get('AP_floor', float('nan')):8.2f}{row.get('unstable_frames', 0):5d}" if floor else "")
                     + "".join(f"{row[c]:8.2f}" for c in cols[1:])
                     + (f"{gap:8.1f}" if gap is not None else f"{'':>8}")
                     + (f"{tr['failure_to_success']:7.1f}{tr['success_to_failure']:7.1f}" if tr else ""))
    seg = "segment_seconds_per_frame"
    times = [f"{name} {row['order_seconds_per_frame'] * 1e3:.1f}"
             + (f" (segment {row[seg] * 1e3:.1f})" if seg in row else "")
             for name, row in result["orders"].items() if "order_seconds_per_frame" in row]
    if times:
        lines.append("order time [ms/frame, wall], segmentation included: " + ", ".join(times))
    lines += format_paired(result.get("paired"), result["suite"])
    return "\n".join(lines)


def average_over_splits(results: list) -> dict:
    """Average AP over the suites evaluated (the paper's "Average" over Seen / Similar / Novel)."""
    from grare_sim.labels.graspnet_noise import spread

    out = {}
    for n in results[0]["orders"]:
        rows = [r["orders"][n] for r in results]
        out[n] = {"AP": float(np.mean([row["AP"] for row in rows]))}
        if all(row.get("AP_variants_frames") for row in rows):  # the Average under each perturbation
            per = [[row["AP"]] + list(np.mean(row["AP_variants_frames"], axis=0)) for row in rows]
            out[n]["AP_floor"] = spread(np.mean(per, axis=0))
    return out


def ap_by_split(results: list, average: dict | None = None) -> dict:
    """split -> order -> AP [%]: the baseline, the other orders as asked, then the swept variants
    (``name@setting``, e.g. ``grare@0.5``) as asked."""
    first = results[0]["orders"]
    plain = [n for n in first if "@" not in n]
    names = sorted(plain, key=lambda n: n != BASELINE) + [n for n in first if "@" in n]
    out = {r["suite"]: {n: float(r["orders"][n]["AP"]) for n in names} for r in results}
    if average:
        out["Average"] = {n: float(average[n]["AP"]) for n in names}
    return out


def gap_roles(orders: dict, subject: str) -> dict | None:
    """The orders of a model card's gap-closed column: how much of the baseline-to-upper-bound AP gap
    ``subject`` closes (None when ``orders``, name -> policy, lacks the baseline or an upper bound)."""
    upper = upper_bound(orders)
    if BASELINE not in orders or upper is None:
        return None
    return {"baseline": BASELINE, "order": subject, "upper_bound": upper}


def write_json(path: str, payload: dict) -> None:
    from grare_sim.rundir import dumps

    with open(path, "w") as fh:
        fh.write(dumps(payload, indent=2))
