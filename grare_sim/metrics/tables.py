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
