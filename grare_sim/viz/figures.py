"""The paper's figures from stored results alone (matplotlib, Agg).

Offline, from an eval payload (what ``grare-sim eval --json`` writes):
ranking curves (DS@K and top-K frame success against K), the AP@mu profile,
per-scene AP gains with the paired bootstrap interval, and the lambda sweep.
Closed loop, from a bench run's config and episodes (``runs/NAME/*.jsonl``):
per-scene GSR gains with the paired bootstrap interval, and one instrumented
scene (the executed grasp's rank and the candidate-score distribution per
cycle, under every order).

Each ``fig_*`` function returns a matplotlib Figure (None when the results
hold nothing to draw); :func:`eval_figures` and :func:`bench_figures` save
them as PNGs.

    python3 -m grare_sim.viz.figures eval.json --out DIR     # or a run directory
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from grare_sim.orders.base import BASELINE
from grare_sim.metrics.stats import paired_bootstrap

#: Colours by name for the built-in orders (a stable look across figures); any other order gets
#: the next colour of matplotlib's cycle.
ORDER_COLORS = {"detector": "#4c72b0", "grare": "#dd8452", "oracle": "#55a868", "random": "#8172b3"}
ORDER_STYLES = {"oracle": "--", "random": ":"}
MU_LEVELS = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
DPI = 120


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _color(order: str, k: int = 0):
    return ORDER_COLORS.get(order, f"C{(k + 4) % 10}")


def _base_orders(suites: list) -> list:
    """Orders present in every suite, without the lambda-sweep variants."""
    names = [n for n in suites[0]["orders"] if "@" not in n]
    return [n for n in names if all(n in s["orders"] for s in suites)]


def _suite_label(suites: list) -> str:
    names = [s["suite"] for s in suites]
    frames = sum(s["frames"] for s in suites)
    return (names[0] if len(names) == 1 else f"mean over {', '.join(names)}") + f", {frames} frames"


# --- offline ------------------------------------------------------------------------------
def fig_ranking(payload: dict):
    """DS@K and top-K frame success against K = 1..50 per order (mean over splits)."""
    suites = payload["suites"]
    if not all("DS@K" in r for s in suites for r in s["orders"].values()):
        return None  # an eval JSON written before the curves were stored
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for k, order in enumerate(_base_orders(suites)):
        for ax, key in zip(axes, ("DS@K", "TopK")):
            y = np.mean([s["orders"][order][key] for s in suites], axis=0)
            ax.plot(np.arange(1, len(y) + 1), y, ORDER_STYLES.get(order, "-"), color=_color(order, k), label=order)
    for ax, what in zip(axes, ("discounted success DS@K (%)", "frames with a success in the top K (%)")):
        ax.set_xlabel("K: rank cut-off (candidates)")
        ax.set_ylabel(what)
        ax.set_xscale("log")  # the orders part at small K
        ax.set_xlim(1, 50)
        ax.set_xticks([1, 2, 5, 10, 20, 50], ["1", "2", "5", "10", "20", "50"])
        ax.set_ylim(0, 102)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("Discounted success at K")
    axes[1].set_title("Top-K frame success")
    fig.suptitle(f"Ranking analysis ({_suite_label(suites)})", fontsize=10)
    fig.tight_layout()
    return fig


def fig_ap_mu(payload: dict):
    """AP@mu against the friction threshold mu per order (mean over splits)."""
    suites = payload["suites"]
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for k, order in enumerate(_base_orders(suites)):
        y = [np.mean([s["orders"][order]["AP@mu"][f"AP@{mu:.1f}"] for s in suites]) for mu in MU_LEVELS]
        ax.plot(MU_LEVELS, y, ORDER_STYLES.get(order, "-"), marker="o", color=_color(order, k), label=order)
    ax.set_xlabel("friction coefficient threshold mu (-)")
    ax.set_ylabel("AP@mu (%)")
    ax.set_xticks(MU_LEVELS)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"AP@mu profile ({_suite_label(suites)})", fontsize=10)
    fig.tight_layout()
    return fig


def scene_ap(suites: list, order: str) -> dict:
    """(suite, scene) -> mean AP [%] of ``order`` over that scene's frames."""
    out = {}
    for s in suites:
        ap = s["orders"][order]["AP_frames"]
        for scene in sorted(set(s["frame_scenes"])):
            vals = [a for a, sc in zip(ap, s["frame_scenes"]) if sc == scene]
            out[(s["suite"], scene)] = float(np.mean(vals))
    return out


def _gain_axes(ax, rows: list, unit: str, what: str) -> None:
    """Per-unit gains as dots, the mean and its paired bootstrap interval as a bar, one row per order."""
    for y, (order, diffs, res, k) in enumerate(rows):
        jitter = np.random.default_rng(y).uniform(-0.15, 0.15, len(diffs))  # seeded: same figure every run
        ax.scatter(diffs, y + jitter, s=14, alpha=0.5, color=_color(order, k), label=f"{order}: per {unit}")
        if res["n"]:
            ax.errorbar([res["mean"]], [y], xerr=[[res["mean"] - res["low"]], [res["high"] - res["mean"]]],
                        fmt="D", color="black", ms=6, capsize=5, lw=2,
                        label=f"{order}: mean {res['mean']:+.1f}, 95 % CI [{res['low']:+.1f}, {res['high']:+.1f}], "
                              f"{100 * res['positive']:.0f} % > 0" + ("" if res["significant"] else " (n.s.)"))
    ax.axvline(0.0, color="grey", lw=1, ls="--")
    ax.set_yticks(range(len(rows)), [f"{o}\nvs detector\n(n = {r['n']})" for o, _, r, _ in rows])
    ax.set_ylabel("order compared with the detector order")
    ax.set_xlabel(what)
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=7, loc="best")


def fig_gain_offline(payload: dict, seed: int = 0):
    """Per-scene AP gain over the detector order with the paired scene bootstrap interval."""
    suites = payload["suites"]
    if BASELINE not in suites[0]["orders"] or not all("frame_scenes" in s for s in suites):
        return None
    base = scene_ap(suites, BASELINE)
    rows = []
    for k, order in enumerate(o for o in _base_orders(suites) if o != BASELINE):
        mine = scene_ap(suites, order)
        units = sorted(base)
        d = np.array([mine[u] - base[u] for u in units])
        rows.append((order, d, paired_bootstrap(d, seed=seed), k))
    if not rows:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 1.2 + 1.1 * len(rows)))
    _gain_axes(ax, rows, "scene", "AP gain over the detector order per scene (AP points, %)")
    ax.set_title(f"Per-scene AP gain, paired bootstrap over scenes ({_suite_label(suites)})", fontsize=10)
    fig.tight_layout()
    return fig


def fig_lambda(payload: dict):
    """AP against the fusion weight lambda per split (needs ``eval --lams``)."""
    suites = payload["suites"]
    swept = sorted({n.split("@", 1)[0] for n in suites[0]["orders"] if "@" in n})  # eval --lams: NAME@LAM
    if not swept:
        return None
    name = swept[0]
    lams = sorted({float(n.split("@", 1)[1]) for n in suites[0]["orders"] if n.startswith(name + "@")})
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for k, s in enumerate(suites):
        y = [s["orders"][f"{name}@{lam:g}"]["AP"] for lam in lams]
        ax.plot(lams, y, marker="o", color=f"C{k}", label=f"{name}, {s['suite']}")
        if BASELINE in s["orders"]:
            ax.axhline(s["orders"][BASELINE]["AP"], color=f"C{k}", ls=":", lw=1,
                       label=f"{BASELINE} order, {s['suite']}")
    if len(suites) > 1:
        ax.plot(lams, [np.mean([s["orders"][f"{name}@{lam:g}"]["AP"] for s in suites]) for lam in lams],
                marker="s", color="black", lw=2, label=f"{name}, mean over splits")
    ax.set_xlabel("fusion weight lambda (0 = detector scores, 1 = GraRe quality)")
    ax.set_ylabel("AP (%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"Lambda sweep ({_suite_label(suites)})", fontsize=10)
    fig.tight_layout()
    return fig


def eval_figures(payload: dict, out_dir) -> list:
    """Write every offline figure the payload supports into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = {"ranking_curves.png": fig_ranking(payload), "ap_mu.png": fig_ap_mu(payload),
            "gain_ap.png": fig_gain_offline(payload, seed=int(payload.get("seed", 0))),
            "lambda_sweep.png": fig_lambda(payload)}
    return _save_all(figs, out)


# --- closed loop ----------------------------------------------------------------------------
def _executed(attempts: list) -> list:
    return [a for a in attempts if a.get("executed_slot", -1) >= 0]


def scene_gsr(episodes: list, order: str) -> dict:
    """(scene, episode, scene seed) -> GSR [%] of ``order`` (NaN when nothing was executed)."""
    out = {}
    for e in episodes:
        if e["order"] != order:
            continue
        exe = _executed(e["attempts"])
        ok = sum(a["outcome"] == "success" for a in exe)
        out[(e["scene"], e["episode"], e.get("scene_seed"))] = 100.0 * ok / len(exe) if exe else float("nan")
    return out


def fig_gain_loop(cfg: dict, episodes: list, seed: int = 0):
    """Per-scene-episode GSR gain over the detector order with the paired bootstrap interval."""
    from grare_sim.metrics.stats import paired_differences

    orders = list(cfg["orders"])
    if BASELINE not in orders or len(orders) < 2:
        return None
    base = scene_gsr(episodes, BASELINE)
    rows = []
    for k, order in enumerate(o for o in orders if o != BASELINE):
        _, d = paired_differences(base, scene_gsr(episodes, order))
        rows.append((order, d, paired_bootstrap(d, seed=seed), k))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 1.2 + 1.1 * len(rows)))
    _gain_axes(ax, rows, "scene-episode", "GSR gain over the detector order per scene-episode (points, %)")
    ax.set_title(f"Per-scene GSR gain in the loop, paired bootstrap ({cfg['detector']}, {cfg['suite']}, "
                 f"seed {cfg['seed']})", fontsize=10)
    fig.tight_layout()
    return fig


def pick_scene(cfg: dict, episodes: list) -> int | None:
    """The scene whose orders part most: largest spread of GSR over the orders (ties: most cycles)."""
    by: dict[int, dict[str, dict]] = {}
    for e in episodes:
        if e["episode"] == 0:
            by.setdefault(e["scene"], {})[e["order"]] = e
    best, key = None, None
    for scene, eps in sorted(by.items()):
        if len(eps) < len(cfg["orders"]):
            continue
        g = [scene_gsr([e], o).popitem()[1] for o, e in eps.items()]
        g = [x for x in g if np.isfinite(x)]
        k = (max(g) - min(g) if g else -1.0, sum(len(e["attempts"]) for e in eps.values()))
        if key is None or k > key:
            best, key = scene, k
    return best


def fig_scene(cfg: dict, episodes: list, scene: int, episode: int = 0):
    """One closed-loop scene: executed grasp's rank per cycle, and the score distribution per cycle."""
    orders = [o for o in cfg["orders"]]
    eps = {e["order"]: e for e in episodes if e["scene"] == scene and e["episode"] == episode}
    orders = [o for o in orders if o in eps]
    if not orders:
        return None
    from matplotlib.ticker import MaxNLocator

    plt = _plt()
    top_rank = max([a["rank_detector"] + 1 for o in orders for a in _executed(eps[o]["attempts"])], default=1)
    fig, axes = plt.subplots(2, len(orders), figsize=(4.8 * len(orders), 6.5), squeeze=False, sharex=True)
    for j, order in enumerate(orders):
        atts = eps[order]["attempts"]
        c = _color(order, j)
        ax = axes[0, j]
        for a in _executed(atts):
            ok = a["outcome"] == "success"
            ax.scatter(a["cycle"], a["rank_detector"] + 1, marker="o" if ok else "x", s=40, color=c)
            if order != BASELINE:
                ax.scatter(a["cycle"], a["rank_order"] + 1, marker="s", s=30, facecolors="none", edgecolors="black")
        ax.scatter([], [], marker="o", color=c, label="rank under the detector order (success)")
        ax.scatter([], [], marker="x", color=c, label="rank under the detector order (failure)")
        if order != BASELINE:
            ax.scatter([], [], marker="s", facecolors="none", edgecolors="black",
                       label=f"rank under the {order} order")
        ax.set_yscale("log")
        ax.set_ylim(0.7, 1.6 * top_rank)
        ax.set_ylabel("rank of the executed grasp (1 = first)")
        ax.set_title(f"{order} order: executed grasps", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        ax = axes[1, j]
        with_scores = [a for a in atts if a.get("scores", {}).get("quantiles")]
        for a in with_scores:
            q = a["scores"]["quantiles"]  # at episode.SCORE_QUANTILES: 0, .1, .25, .5, .75, .9, 1
            x = a["cycle"]
            ax.add_patch(plt.Rectangle((x - 0.3, q[2]), 0.6, q[4] - q[2], facecolor=c, alpha=0.45, edgecolor=c))
            ax.plot([x, x], [q[1], q[2]], color=c, lw=1)
            ax.plot([x, x], [q[4], q[5]], color=c, lw=1)
            ax.plot([x - 0.3, x + 0.3], [q[3], q[3]], color="black", lw=1.5)
            ax.scatter([x, x], [q[0], q[6]], s=6, color=c)
            if a["scores"].get("executed") is not None:
                ax.scatter(x, a["scores"]["executed"], marker="*", s=90, color="black", zorder=3)
        ax.add_patch(plt.Rectangle((0, 0), 0, 0, facecolor=c, alpha=0.45, label="candidate scores: 25-75 %"))
        ax.plot([], [], color=c, lw=1, label="10-90 % (dots: min, max)")
        ax.plot([], [], color="black", lw=1.5, label="median")
        ax.scatter([], [], marker="*", s=90, color="black", label="executed candidate")
        ax.autoscale_view()
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("cycle")
        # the detector order scores a candidate by minus its detector rank
        ax.set_ylabel("detector order score: -rank (-)" if order == BASELINE else f"{order} order score (-)")
        ax.set_title(f"{order} order: score distribution per cycle" + ("" if with_scores else " (not recorded)"),
                     fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    e0 = eps[orders[0]]
    fig.suptitle(f"Scene {scene} ({e0.get('difficulty', '')}), episode {episode}: {cfg['detector']} detector, "
                 f"{cfg['suite']}, seed {cfg['seed']}", fontsize=10)
    fig.tight_layout()
    return fig


def bench_figures(cfg: dict, episodes: list, out_dir, scene: int | None = None) -> list:
    """Write the closed-loop figures into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    seed = cfg["seed"] if isinstance(cfg.get("seed"), int) else 0  # pooled runs join the seeds in a string
    figs = {"gain_gsr.png": fig_gain_loop(cfg, episodes, seed=seed)}
    scene = scene if scene is not None else pick_scene(cfg, episodes)
    if scene is not None:
        figs[f"scene{scene}_ranks_scores.png"] = fig_scene(cfg, episodes, scene)
    return _save_all(figs, out)


def _save_all(figs: dict, out: Path) -> list:
    plt = _plt()
    files = []
    for name, fig in figs.items():
        if fig is None:
            continue
        fig.savefig(out / name, dpi=DPI)
        plt.close(fig)
        files.append(out / name)
    return files


def main(argv=None) -> int:
    import argparse

    from grare_sim.errors import ConfigError, GrareSimError

    ap = argparse.ArgumentParser(prog="python3 -m grare_sim.viz.figures",
                                 description="Write the paper's figures from an eval JSON or a bench run directory.")
    ap.add_argument("results", help="eval JSON (grare-sim eval --json) or a bench run directory")
    ap.add_argument("--out", default=None, help="output folder (default: beside the results)")
    ap.add_argument("--scene", type=int, default=None, help="bench: the instrumented scene (default: the one "
                    "where the orders' GSR differ most)")
    args = ap.parse_args(argv)
    src = Path(args.results)
    try:
        if src.is_dir():
            from grare_sim.rundir import RunDir

            recs = RunDir(src).read()
            cfg, episodes = recs.config, recs.episodes
            files = bench_figures(cfg, episodes, args.out or src, scene=args.scene)
        elif src.is_file():
            files = eval_figures(json.loads(src.read_text()), args.out or src.parent)
        else:
            raise ConfigError(f"no such eval JSON or run directory {src}")
    except GrareSimError as exc:
        print(f"grare-sim: error: {exc}", file=sys.stderr)
        return 2
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


if __name__ == "__main__":
    sys.exit(main())
