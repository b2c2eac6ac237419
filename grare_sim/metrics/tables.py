"""The per-order tables both bench protocols print: ranks, planning, latency, failure kinds.

Apart from :mod:`grare_sim.bench.report` so that the paired-state statistics print them without importing the
episodes protocol's report (and it theirs).
"""

from __future__ import annotations

from grare_sim.metrics.closed_loop import LATENCY_PARTS


def _stat(s: dict) -> str:
    return f"{s['mean']:.2f} [{s['min']:.2f}, {s['max']:.2f}]" if s["n"] else "-"


def format_shared_tables(summary: dict) -> list:
    """Lines of the tables both protocols print per order: ranks, planning, latency, failure kinds."""
    orders = summary["config"]["orders"]
    L = ["", "Rank of executed grasps under the detector order (promoted / same / demoted, mean rank D -> order)"]
    for o in orders:
        s = summary["orders"].get(o)
        if s:
            r = s["rank_shift"]
            L.append(f"  {o:<10} {r['promoted']} / {r['same']} / {r['demoted']}, "
                     f"{r['mean_rank_detector']:.1f} -> {r['mean_rank_order']:.1f}")
    L += ["", "Planning trace (plans, failed plans, retries over seeds)"]
    for o in orders:
        s = summary["orders"].get(o)
        if s:
            p = s["planning"]
            L.append(f"  {o:<10} {p['plans']} plans, {p['failed_plans']} failed, {p['retries']} retries")
    L += ["", "Latency per executed attempt, s: mean [min, max]"]
    for o in orders:
        s = summary["orders"].get(o)
        if s:
            parts = [p for p in LATENCY_PARTS if p in s["latency"]]
            if "segment" in s["latency"]:  # inside "order"
                parts.insert(parts.index("order") + 1 if "order" in parts else len(parts), "segment")
            L.append(f"  {o:<10} " + ", ".join(f"{p.replace('_wall', '')} {_stat(s['latency'][p])}"
                                                for p in parts))
    L += ["", "Failure kinds"]
    for o in orders:
        s = summary["orders"].get(o)
        if s:
            f = s["failures"]
            line = f"  {o:<10} " + (", ".join(f"{k} {v}" for k, v in sorted(f.items())) or "none")
            lost = s.get("slips_lost_at") or {}
            if lost:
                line += " (slips lost at " + ", ".join(f"{k} {v}" for k, v in sorted(lost.items())) + ")"
            if s.get("empty_bin_views"):
                line += (f"; and {s['empty_bin_views']} closing views of an empty bin "
                         "(the stopping rule's, not failures)")
            L.append(line)
    return L


def run_settings(cfg: dict) -> str:
    """What a run changed from the defaults that the header does not name otherwise: the cycle limit
    and the loop's parameters (``--max-cycles``, ``--loop``), as ``, max cycles 5, loop k=v ...``."""
    from grare_sim.loop.config import DEFAULT_LOOP
    from grare_sim.loop.episode import MAX_CYCLES

    out = f", max cycles {cfg['max_cycles']}" if cfg.get("max_cycles", MAX_CYCLES) != MAX_CYCLES else ""
    default = DEFAULT_LOOP.to_dict()
    changed = [f"{k}={v}" for k, v in (cfg.get("loop") or {}).items() if default.get(k) != v]
    return out + (f", loop {' '.join(changed)}" if changed else "")
