"""Figures of a paired-state run (``grare-sim bench --protocol paired-state``).

Every order decided from the same states, so the comparison is per decision: at each cycle the
order's executed grasp and the detector order's, both run from that cycle's saved state. A
scene-episode's cycles follow one another on one pile and are not independent: the bootstrap
resamples scene-episodes (the unit the episodes protocol resamples), keeping each one's decisions
together. GSR and MCF of the branch the episode followed are given as that branch's (a mix of the
orders' choices); completion (CR) belongs to the episodes protocol and is not given here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from grare_sim.version import __version__
from grare_sim.metrics.closed_loop import executed, max_consecutive_failures, summarize
from grare_sim.errors import ConfigError
from grare_sim.orders.base import BASELINE
from grare_sim.metrics.stats import LEVEL, RESAMPLES

#: Per-order figures of :func:`grare_sim.metrics.closed_loop.summarize` that stay true of decisions
#: made on states another order's choices led to (CR and MCF are episode figures: left out).
DECISION_FIGURES = ("attempts", "successes", "GSR", "LAT", "rank_shift", "planning", "latency", "failures",
                    "empty_bin_views", "slips_lost_at")


def unit_of(e: dict) -> tuple:
    """A scene-episode: the same scene drawn from the same seed."""
    return (e.get("scene_seed"), e["scene"], e["episode"])


def cluster_bootstrap(groups, resamples: int = RESAMPLES, seed: int = 0, level: float = LEVEL) -> dict:
    """Percentile bootstrap of the mean over pooled values, resampling whole groups.

    Args:
        groups: one sequence of values per group (a scene-episode's per-decision differences);
            empty groups carry nothing and are left out.
        resamples: bootstrap resamples of as many groups, drawn with replacement.
        seed: seeds the numpy Generator (same seed, same interval).
        level: coverage of the two-sided percentile interval, in (0, 1).

    Returns:
        {'mean' (of all values), 'low', 'high', 'n' (values), 'units' (groups), 'positive' and
        'negative' (shares of values above and below zero), 'resamples', 'level', 'significant'
        (the interval excludes zero)}; with no values the numbers are NaN and ``significant``
        is False.
    """
    if not 0.0 < float(level) < 1.0:
        raise ConfigError(f"bootstrap level must lie in (0, 1); got {level}")
    if int(resamples) < 1:
        raise ConfigError(f"bootstrap resamples must be at least 1; got {resamples}")
    groups = [np.asarray(g, dtype=np.float64).ravel() for g in groups]
    groups = [g[np.isfinite(g)] for g in groups]
    groups = [g for g in groups if len(g)]
    out = {"n": int(sum(len(g) for g in groups)), "units": len(groups), "resamples": int(resamples),
           "level": float(level)}
    if not groups:
        nan = float("nan")
        return dict(out, mean=nan, low=nan, high=nan, positive=nan, negative=nan, significant=False)
    sums = np.array([g.sum() for g in groups])
    counts = np.array([len(g) for g in groups], dtype=np.float64)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(groups), size=(int(resamples), len(groups)))
    means = sums[idx].sum(axis=1) / counts[idx].sum(axis=1)  # each resample's pooled mean
    alpha = (1.0 - float(level)) / 2.0
    low, high = (float(x) for x in np.quantile(means, [alpha, 1.0 - alpha]))
    allv = np.concatenate(groups)
    if np.ptp(allv) == 0:  # a constant sample: quantiles of identical means can differ in the last bit
        low = high = float(allv[0])
    return dict(out, mean=float(allv.mean()), low=low, high=high, positive=float(np.mean(allv > 0)),
                negative=float(np.mean(allv < 0)), significant=bool(low > 0 or high < 0))


def _by_unit(orders: list, episodes: list) -> tuple[dict, int]:
    """unit -> order -> episode record, for units recorded under every order; and how many were not."""
    by: dict = {}
    for e in episodes:
        by.setdefault(unit_of(e), {})[e["order"]] = e
    common = {u: r for u, r in by.items() if all(o in r for o in orders)}
    return dict(sorted(common.items(), key=lambda kv: str(kv[0]))), len(by) - len(common)


def compare(order: str, units: dict, seed: int = 0) -> dict:
    """``order`` against the detector order, decision by decision over ``units`` (see :func:`_by_unit`).

    The success difference [percentage points] counts the decisions where both executed a grasp;
    those where only one did are counted apart. Agreement is the share of decisions, where either
    executed one, on which both picked the same grasp.
    """
    groups, one_only, base_only, same, either = [], 0, 0, 0, 0
    for recs in units.values():
        diffs = []
        for a, b in zip(recs[order]["attempts"], recs[BASELINE]["attempts"]):
            ea, eb = a["executed_slot"] >= 0, b["executed_slot"] >= 0
            if ea and eb:
                diffs.append(100.0 * ((a["outcome"] == "success") - (b["outcome"] == "success")))
            one_only += ea and not eb
            base_only += eb and not ea
            either += ea or eb
            same += (ea or eb) and a["executed_slot"] == b["executed_slot"]
        groups.append(diffs)
    return {"success": cluster_bootstrap(groups, seed=seed), "agree": same, "either": either,
            "agreement": same / either if either else float("nan"),
            "only_order_executed": one_only, "only_baseline_executed": base_only}


def followed_branch(units: dict, orders: list) -> dict:
    """GSR and MCF of the branch each scene-episode followed (its followed order's decision each cycle)."""
    runs, counts = [], {o: 0 for o in orders}
    for recs in units.values():
        first = recs[orders[0]]["attempts"]
        branch = [recs[a["followed"]]["attempts"][i] for i, a in enumerate(first)]
        for a in first:
            counts[a["followed"]] += 1
        runs.append(branch)
    exe = [a for b in runs for a in executed(b)]
    succ = sum(a["outcome"] == "success" for a in exe)
    mcf = [max_consecutive_failures(b) for b in runs]
    return {"attempts": len(exe), "successes": succ, "GSR": 100.0 * succ / len(exe) if exe else float("nan"),
            "MCF": max(mcf, default=0), "MCF_mean": float(np.mean(mcf)) if mcf else float("nan"),
            "followed": counts}


def _order_figures(eps: list) -> dict:
    s = summarize(eps)
    out = {k: s[k] for k in DECISION_FIGURES}
    out["per_difficulty"] = {d: {k: v[k] for k in ("attempts", "successes", "GSR")}
                             for d, v in s["per_difficulty"].items()}
    seg = [a["timings"]["segment"] for e in eps for a in executed(e["attempts"]) if "segment" in a["timings"]]
    if seg:  # the mask provider's share of "order" (and so of LAT)
        out["latency"]["segment"] = {"mean": float(np.mean(seg)), "min": float(np.min(seg)),
                                     "max": float(np.max(seg)), "n": len(seg)}
    return out


def summarize_paired(cfg: dict, episodes: list, errors: list | None = None, skipped: dict | None = None) -> dict:
    """Every figure of a paired-state run: per order over its decisions, against the detector order
    decision by decision, the followed branch, the cost, per scene."""
    from grare_sim.loop.episode import BRANCH_RULE, PAIRED

    orders = list(cfg["orders"])
    errors = list(errors or [])
    units, partial = _by_unit(orders, episodes)
    err_units = {unit_of(e) for e in errors}
    out: dict[str, Any] = {"version": __version__, "protocol": PAIRED, "config": cfg,
                          "branch_rule": next((e.get("branch_rule") for e in episodes), BRANCH_RULE),
                          "errors": len(err_units), "error_messages": sorted({e.get("error", "") for e in errors})[:10],
                          "skipped_records": dict(skipped or {}), "units": len(units), "excluded": partial,
                          "orders": {}, "scenes": {}}
    first = [r[orders[0]] for r in units.values()]
    out["cost"] = {"observations": sum(len(e["attempts"]) for e in first),
                   "decisions": sum(len(e["attempts"]) for e in first) * len(orders),
                   "executions": sum(e.get("executions", 0) for e in first),
                   "wall_seconds": float(sum(e.get("wall_seconds") or 0.0 for e in first))}
    for o in orders:
        eps = [r[o] for r in units.values()]
        out["orders"][o] = _order_figures(eps) if eps else None
    out["followed"] = followed_branch(units, orders) if units else None
    seed = int(str(cfg.get("seed", 0)).split(",")[0])
    out["paired"] = {o: compare(o, units, seed=seed) for o in orders if o != BASELINE} \
        if BASELINE in orders and units else {}
    slots = [tuple(r[o]["attempts"][i]["executed_slot"] for o in orders) for r in units.values()
             for i in range(len(r[orders[0]]["attempts"]))]
    slots = [s for s in slots if max(s) >= 0]
    out["all_agree"] = {"agree": sum(len(set(s)) == 1 for s in slots), "either": len(slots)}
    for u, recs in units.items():
        sc = out["scenes"].setdefault(str(u[1]), {"difficulty": recs[orders[0]]["difficulty"], "orders": {}})
        for o in orders:
            row = sc["orders"].setdefault(o, {"attempts": 0, "successes": 0})
            exe = executed(recs[o]["attempts"])
            row["attempts"] += len(exe)
            row["successes"] += sum(a["outcome"] == "success" for a in exe)
    for sc in out["scenes"].values():
        for row in sc["orders"].values():
            row["GSR"] = 100.0 * row["successes"] / row["attempts"] if row["attempts"] else float("nan")
    return out


def in_words(order: str, res: dict) -> str:
    """What a success-difference interval says, in words."""
    if not res["n"]:
        return "no decision on which both executed a grasp"
    pct = int(round(res["level"] * 100))
    if res["low"] > 0:
        return f"{order}'s choices succeed more often than the detector order's (the {pct} % interval lies above 0)"
    if res["high"] < 0:
        return f"{order}'s choices succeed less often than the detector order's (the {pct} % interval lies below 0)"
    return f"no difference decided: the {pct} % interval includes 0"


def _n(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def _pct(n: int, d: int) -> str:
    return f"{100 * n / d:.0f} % ({n} of {d})" if d else "-"


def format_paired_tables(summary: dict) -> str:
    """The paired-state run's tables, as text."""
    from grare_sim.metrics.tables import format_shared_tables, run_settings

    cfg, orders = summary["config"], summary["config"]["orders"]
    cost, fb = summary["cost"], summary["followed"]
    L = [f"grare-sim bench --protocol paired-state: detector {cfg['detector']}, suite {cfg['suite']}, seed "
         f"{cfg['seed']}, {cfg['episodes_per_scene']} episode(s) per scene, planner {cfg['planner']}, "
         f"GraRe masks {cfg.get('masks', 'truth')}{run_settings(cfg)}; orders {' / '.join(orders)}",
         f"Every order decides from the same saved state each cycle; {_n(summary['units'], 'scene-episode')}, "
         f"{cost['observations']} observations, {cost['decisions']} decisions, {cost['executions']} executions "
         f"in physics (orders that picked the same grasp shared one), {cost['wall_seconds']:.0f} s of worker "
         f"wall time",
         f"Branch followed: {summary['branch_rule']}"
         + (" (" + ", ".join(f"{o} {n}" for o, n in fb["followed"].items()) + " cycles)" if fb else ""), ""]
    L.append(f"{'order':<12}{'decisions executed':>20}{'successes':>11}{'decision GSR %':>16}{'LAT s':>8}")
    for o in orders:
        s = summary["orders"].get(o)
        if s:
            L.append(f"{o:<12}{s['attempts']:>20}{s['successes']:>11}{s['GSR']:>16.1f}{s['LAT']:>8.2f}")
    L.append("decision GSR: successes among the order's executed decisions, each run from the state of that "
             "cycle; LAT is detect + order per executed decision")
    if summary.get("errors"):
        L.append(f"Errored scene-episodes (counted, not in the figures above): {summary['errors']}")
        L += [f"  {m}" for m in summary.get("error_messages", [])]
    if summary.get("excluded"):
        L.append(f"Scene-episodes not recorded under every order (left out): {summary['excluded']}")
    skipped = summary.get("skipped_records") or {}
    if skipped:
        L.append("Records skipped when reading the run directory: "
                 + ", ".join(f"{n} {k}" for k, n in sorted(skipped.items())))
    p = summary.get("paired") or {}
    if p:
        some = next(iter(p.values()))["success"]
        L += ["", f"Paired against the detector order, decision by decision (bootstrap over "
                  f"{_n(some['units'], 'scene-episode')}, each one's decisions kept together, {some['resamples']:,} "
                  f"resamples)"]
        for o, c in p.items():
            r = c["success"]
            if r["n"]:
                L.append(f"  {o:<10} success difference {r['mean']:+.2f} pts [{r['low']:+.2f}, {r['high']:+.2f}] "
                         f"({int(round(r['level'] * 100))} % CI over {_n(r['n'], 'decision')} in "
                         f"{_n(r['units'], 'scene-episode')}; {100 * r['positive']:.0f} % better, "
                         f"{100 * r['negative']:.0f} % worse)")
            L.append(f"  {'':<10} {in_words(o, r)}")
            L.append(f"  {'':<10} same grasp as the detector order on {_pct(c['agree'], c['either'])} of the "
                     f"decisions where either executed one; only {o} executed {c['only_order_executed']}, only "
                     f"the detector order {c['only_baseline_executed']}")
    aa = summary.get("all_agree") or {}
    if aa.get("either") and len(orders) > 2:
        L.append(f"All {len(orders)} orders picked the same grasp on {_pct(aa['agree'], aa['either'])} of the "
                 f"decisions where any executed one")
    if fb:
        L += ["", f"Followed branch (a mix of the orders' choices, not one order's episode): GSR {fb['GSR']:.1f} % "
                  f"({fb['successes']}/{fb['attempts']}), MCF {fb['MCF']} (mean {fb['MCF_mean']:.1f} per "
                  f"scene-episode)",
              "CR is not measured by this protocol (the states visited follow the branch rule): "
              "use --protocol episodes"]
    L += format_shared_tables(summary)
    L += ["", "Per scene (decision GSR %)"]
    for idx, sc in summary["scenes"].items():
        cells = [f"{o} {r['GSR']:.0f}" if (r := sc["orders"].get(o)) and r["attempts"] else f"{o} -"
                 for o in orders]
        L.append(f"  scene {idx:>2} ({sc['difficulty']:<6}) " + "  ".join(cells))
    return "\n".join(L)
