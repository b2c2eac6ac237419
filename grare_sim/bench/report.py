"""Tables and plots of a bench run (``grare-sim report runs/NAME`` and the end of ``bench``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from grare_sim.version import __version__
from grare_sim.metrics.closed_loop import cleared, executed, max_consecutive_failures, successes, summarize
from grare_sim.orders.base import BASELINE
from grare_sim.loop.episode import EPISODES, PAIRED
from grare_sim.metrics.tables import format_shared_tables, run_settings

DIFFICULTIES = ("easy", "medium", "hard")


def summarize_run(cfg: dict, episodes: list, errors: list | None = None, skipped: dict | None = None) -> dict:
    """Every figure of the run, per order and per scene, the paired statistics, plus the configuration.

    ``errors`` (episodes that raised) are counted per order; the paired
    statistics use only scene-episodes that finished under every order.
    ``skipped`` counts records the reader left out, by reason. A paired-state run's figures are
    :func:`grare_sim.metrics.paired.summarize_paired`'s.
    """
    if cfg.get("protocol", EPISODES) == PAIRED:
        from grare_sim.metrics.paired import summarize_paired

        return summarize_paired(cfg, episodes, errors, skipped)
    orders = list(cfg["orders"])
    errors = list(errors or [])
    out: dict[str, Any] = {"version": __version__, "config": cfg, "orders": {}, "scenes": {},
                          "errors": {o: sum(e["order"] == o for e in errors) for o in orders},
                          "error_messages": sorted({e.get("error", "") for e in errors})[:10],
                          "skipped_records": dict(skipped or {})}
    for o in orders:
        eps = [e for e in episodes if e["order"] == o]
        out["orders"][o] = summarize(eps) if eps else None
        seg = [a["timings"]["segment"] for e in eps for a in executed(e["attempts"]) if "segment" in a["timings"]]
        if seg:  # the mask provider's share of "order" (and so of LAT)
            out["orders"][o]["latency"]["segment"] = {"mean": float(np.mean(seg)), "min": float(np.min(seg)),
                                                      "max": float(np.max(seg)), "n": len(seg)}
    for e in sorted(episodes, key=lambda e: (e["scene"], e["episode"], e["order"])):
        sc = out["scenes"].setdefault(str(e["scene"]), {"difficulty": e["difficulty"], "orders": {}})
        row = sc["orders"].setdefault(e["order"], {"episodes": 0, "attempts": 0, "successes": 0, "cleared": 0,
                                                   "objects_total": 0, "objects_placed": 0, "MCF": 0})
        row["episodes"] += 1
        row["attempts"] += len(executed(e["attempts"]))
        row["successes"] += successes(e["attempts"])
        row["cleared"] += int(cleared(e))
        row["objects_total"] += e["objects_total"]
        row["objects_placed"] += e["objects_placed"]
        row["MCF"] = max(row["MCF"], max_consecutive_failures(e["attempts"]))
    for sc in out["scenes"].values():
        for row in sc["orders"].values():
            row["GSR"] = 100.0 * row["successes"] / row["attempts"] if row["attempts"] else float("nan")
            row["CR"] = 100.0 * row["cleared"] / row["episodes"]
    out["paired"] = paired_stats(orders, episodes, errors, seed=int(str(cfg.get("seed", 0)).split(",")[0]))
    return out


def run_masks(cfg: dict) -> str:
    """GraRe's mask provider of a run; runs recorded before ``--masks`` existed used the truth."""
    return str(cfg.get("masks", "truth"))


def _unit(e: dict) -> tuple:
    """A scene-episode: the same scene drawn from the same seed under every order."""
    return (e.get("scene_seed"), e["scene"], e["episode"]) if "scene_seed" in e else (e["scene"], e["episode"])


def paired_stats(orders: list, episodes: list, errors: list, seed: int = 0) -> dict:
    """Each order against the detector order: paired bootstrap over scene-episodes of GSR, CR and MCF."""
    from grare_sim.metrics.stats import paired_bootstrap

    if BASELINE not in orders or len(orders) < 2:
        return {}
    by: dict[str, dict[tuple, dict[str, float]]] = {o: {} for o in orders}
    for e in episodes:
        exe = executed(e["attempts"])
        by[e["order"]][_unit(e)] = {
            "GSR": 100.0 * successes(e["attempts"]) / len(exe) if exe else float("nan"),
            "CR": 100.0 * cleared(e), "MCF": float(max_consecutive_failures(e["attempts"]))}
    units = set().union(*(by[o].keys() for o in orders)) | {_unit(e) for e in errors}
    common = sorted((u for u in units if all(u in by[o] for o in orders)), key=str)
    out: dict[str, Any] = {"units": len(common), "excluded": len(units) - len(common)}
    for o in orders:
        if o == BASELINE:
            continue
        out[o] = {}
        for m in ("GSR", "CR", "MCF"):
            d = [by[o][u][m] - by[BASELINE][u][m] for u in common]
            out[o][m] = dict(paired_bootstrap(d, seed=seed), units_to_decide=units_to_decide(d))
    return out


def units_to_decide(diffs) -> int | None:
    """Scene-episodes a 95 % interval needs to exclude zero if the mean difference and its spread stay
    as measured (normal approximation, n = (1.96 sd / mean)^2); None when it cannot be told."""
    d = np.asarray([x for x in diffs if np.isfinite(x)], float)
    if len(d) < 2 or d.mean() == 0 or d.std(ddof=1) == 0:
        return None
    return int(np.ceil((1.96 * d.std(ddof=1) / abs(d.mean())) ** 2))


def _pair(summary: dict, key, fmt="{:.1f}") -> str:
    vals = []
    for o in summary["config"]["orders"]:
        s = summary["orders"].get(o)
        v = key(s) if s else None
        vals.append("-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v))
    return " / ".join(vals)


def format_paired(summary: dict) -> list:
    """Lines of the paired comparison against the detector order."""
    from grare_sim.metrics.stats import format_interval

    p = summary.get("paired") or {}
    if not p:
        return []
    L = ["", f"Paired against the detector order (bootstrap over {p['units']} scene-episodes, 10,000 resamples; "
             f"{p['excluded']} excluded: not finished under every order)"]
    for o, ms in p.items():
        if not isinstance(ms, dict):
            continue
        for m, unit in (("GSR", " pts"), ("CR", " pts"), ("MCF", "")):
            L.append(f"  {o:<10} {m:<4} {format_interval(ms[m], unit)}")
        need = ms["GSR"].get("units_to_decide")
        if need is not None and not ms["GSR"]["significant"]:
            L.append(f"  {'':<10} at this GSR difference and spread, about {need} scene-episodes would give an "
                     f"interval that excludes zero (--episodes-per-scene, --suite sim100)")
    return L


def run_protocol(cfg: dict) -> str:
    """The protocol that wrote a run (runs recorded before the paired-state protocol: episodes)."""
    return str(cfg.get("protocol", EPISODES))


def format_tables(summary: dict) -> str:
    """The paper's Table real_robot and the supplement's tables, as text (a paired-state run's own)."""
    if summary.get("protocol") == PAIRED:
        from grare_sim.metrics.paired import format_paired_tables

        return format_paired_tables(summary)
    cfg = summary["config"]
    orders = cfg["orders"]
    head = " / ".join(orders)
    L = [f"grare-sim bench: detector {cfg['detector']}, suite {cfg['suite']}, seed {cfg['seed']}, "
         f"{cfg['episodes_per_scene']} episode(s) per scene, planner {cfg['planner']}, "
         f"GraRe masks {run_masks(cfg)}{run_settings(cfg)}; cells are {head}", ""]
    L.append(f"{'Detector':<12}{'GSR %':>18}{'CR %':>18}{'MCF':>12}{'LAT s':>16}")
    L.append(f"{cfg['detector']:<12}{_pair(summary, lambda s: s['GSR']):>18}{_pair(summary, lambda s: s['CR']):>18}"
             f"{_pair(summary, lambda s: s['MCF'], '{:d}'):>12}{_pair(summary, lambda s: s['LAT'], '{:.2f}'):>16}")
    L.append("LAT is detect + order per executed attempt; GraRe's order includes its object segmentation")
    L.append(f"MCF is the longest failure run of any scene-episode; mean over scene-episodes "
             f"{_pair(summary, lambda s: s['MCF_mean'], '{:.1f}')}")
    errs = summary.get("errors") or {}
    if any(errs.values()):
        L.append("Errored episodes (counted, not in the figures above): "
                 + ", ".join(f"{o} {errs.get(o, 0)}" for o in orders))
        L += [f"  {m}" for m in summary.get("error_messages", [])]
    skipped = summary.get("skipped_records") or {}
    if skipped:
        L.append("Records skipped when reading the run directory: "
                 + ", ".join(f"{n} {k}" for k, n in sorted(skipped.items())))
    L += format_paired(summary)
    L += ["", "Successes / attempts and cleared / total episodes"]
    for o in orders:
        s = summary["orders"].get(o)
        if s:
            placed = s.get("objects_placed", s["objects_total"] - s["objects_left"] - s["pushed_out"])  # older runs
            L.append(f"  {o:<10} {s['successes']}/{s['attempts']} grasps, {s['cleared']}/{s['episodes']} cleared, "
                     f"{placed}/{s['objects_total']} objects placed, {s['objects_left']} left, "
                     f"{s['pushed_out']} pushed out, "
                     f"{s['objects_total'] - placed - s['objects_left'] - s['pushed_out']} dropped "
                     f"outside the bins")
    L += ["", "Completion per difficulty (CR %, GSR %)"]
    for d in DIFFICULTIES:
        cells = []
        for o in orders:
            pd = (summary["orders"].get(o) or {}).get("per_difficulty", {}).get(d)
            cells.append(f"{pd['CR']:.0f} / {pd['GSR']:.0f}" if pd else "-")
        L.append(f"  {d:<8}" + "".join(f"{o}: {c:<12}" for o, c in zip(orders, cells)))
    L += format_shared_tables(summary)
    L += ["", "Per scene (GSR % / CR %)"]
    for idx, sc in summary["scenes"].items():
        cells = []
        for o in orders:
            r = sc["orders"].get(o)
            cells.append(f"{o} {r['GSR']:.0f}/{r['CR']:.0f}" if r else f"{o} -")
        L.append(f"  scene {idx:>2} ({sc['difficulty']:<6}) " + "  ".join(cells))
    return "\n".join(L)


def format_seed_table(runs: list) -> str:
    """One row per run (seed) and the mean +- sample SD over runs of GSR, CR, MCF and LAT."""
    orders = runs[0][0]["orders"]
    # paired-state: the orders' decision GSR and LAT (CR and MCF are episode figures)
    keys = ("GSR", "LAT") if run_protocol(runs[0][0]) == PAIRED else ("GSR", "CR", "MCF", "LAT")
    L = [f"{'seed':<8}" + "".join(f"{k + ' ' + o:>18}" for k in keys for o in orders)]
    vals: dict[tuple[str, str], list[float]] = {(k, o): [] for k in keys for o in orders}
    for cfg, summ in runs:
        row = f"{cfg['seed']:<8}"
        for k in keys:
            for o in orders:
                v = (summ["orders"].get(o) or {}).get(k, float("nan"))
                vals[(k, o)].append(v)
                row += f"{v:18.2f}"
        L.append(row)
    row = f"{'mean+-sd':<8}"
    for k in keys:
        for o in orders:
            v = np.asarray(vals[(k, o)], float)
            sd = v.std(ddof=1) if len(v) > 1 else 0.0
            row += f"{f'{np.nanmean(v):.2f}+-{sd:.2f}':>18}"
    L.append(row)
    return "\n".join(L)


def write_plots(summary: dict, episodes: list, out: Path) -> list:
    """PNG plots: completion matrix, executed-grasp rank D vs R, GSR / CR per difficulty (a paired-state
    run: the rank plot only; the others show episodes' completion)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)  # e.g. a new --plots folder for pooled runs
    orders = summary["config"]["orders"]
    if summary.get("protocol") == PAIRED:
        return [_rank_scatter(orders, episodes, out, plt)]
    scenes = sorted(summary["scenes"], key=int)
    files = []
    # completion matrix: rows = detector x order, columns = scenes, cell = objects placed / total
    mat = np.full((len(orders), len(scenes)), np.nan)
    for i, o in enumerate(orders):
        for j, s in enumerate(scenes):
            r = summary["scenes"][s]["orders"].get(o)
            if r and r["objects_total"]:
                mat[i, j] = 100.0 * r["objects_placed"] / r["objects_total"]
    fig, ax = plt.subplots(figsize=(1 + 0.7 * len(scenes), 1.2 + 0.6 * len(orders)))
    im = ax.imshow(mat, vmin=0, vmax=100, cmap="Blues")
    ax.set_xticks(range(len(scenes)), [f"S{s}" for s in scenes])
    ax.set_yticks(range(len(orders)), [f"{summary['config']['detector']} / {o}" for o in orders])
    for i in range(len(orders)):
        for j in range(len(scenes)):
            if np.isfinite(mat[i, j]):
                ax.text(j, i, f"{mat[i, j]:.0f}", ha="center", va="center", fontsize=8,
                        color="white" if mat[i, j] > 60 else "black")
    ax.set_title("Objects cleared per scene (%)")
    fig.colorbar(im, ax=ax, fraction=0.03)
    fig.tight_layout()
    files.append(out / "completion_matrix.png")
    fig.savefig(files[-1], dpi=120)
    plt.close(fig)
    files.append(_rank_scatter(orders, episodes, out, plt))
    # GSR / CR per difficulty
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2))
    width = 0.8 / max(1, len(orders))
    for k, metric in enumerate(("GSR", "CR")):
        ax = axes[k]
        for i, o in enumerate(orders):
            pd = (summary["orders"].get(o) or {}).get("per_difficulty", {})
            vals = [pd.get(d, {}).get(metric, np.nan) for d in DIFFICULTIES]
            ax.bar(np.arange(3) + i * width, vals, width, label=o)
        ax.set_xticks(np.arange(3) + width * (len(orders) - 1) / 2, DIFFICULTIES)
        ax.set_ylim(0, 105)
        ax.set_title(f"{metric} %")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    files.append(out / "difficulty.png")
    fig.savefig(files[-1], dpi=120)
    plt.close(fig)
    # the paper's figures: per-scene GSR gain with the paired bootstrap, one instrumented scene
    from grare_sim.viz.figures import bench_figures

    files += bench_figures(summary["config"], episodes, out)
    return files


def _rank_scatter(orders: list, episodes: list, out: Path, plt) -> Path:
    """Executed-grasp rank under D vs under the evaluated order."""
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    for o in orders:
        if o == BASELINE:
            continue
        pts = np.array([(a["rank_detector"], a["rank_order"]) for e in episodes if e["order"] == o
                        for a in executed(e["attempts"])])
        if len(pts):
            ok = np.array([a["outcome"] == "success" for e in episodes if e["order"] == o
                           for a in executed(e["attempts"])])
            ax.scatter(pts[ok, 0], pts[ok, 1], s=14, label=f"{o}: success", alpha=0.7)
            ax.scatter(pts[~ok, 0], pts[~ok, 1], s=14, marker="x", label=f"{o}: failure", alpha=0.7)
    lim = max(1, ax.get_xlim()[1], ax.get_ylim()[1])
    ax.plot([0, lim], [0, lim], "k--", lw=0.8)
    ax.set_xlabel("rank under the detector order")
    ax.set_ylabel("rank under the evaluated order")
    ax.set_title("Executed grasps")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "rank_scatter.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
