"""The docs' Results page, generated from the stored results under results/ (never typed).

    python scripts/docs_results.py          # rewrite the block between the results markers in docs/results.md
    python scripts/docs_results.py --check  # exit 1 when docs/results.md's block differs from the results

Inputs are those of ``scripts/readme_figures.py`` (the bench run directories under
``results/bench/`` it names, and its eval results), with which this page shares its tables: each
run group gets README's table, then the supplement's tables of the same records (per difficulty,
per scene, failure kinds, latency per stage, ranks and planning) and the environment it ran in.
"""

from __future__ import annotations

import sys
from pathlib import Path

# this checkout's scripts and package, whatever is installed
sys.path[:0] = [str(Path(__file__).resolve().parent), str(Path(__file__).resolve().parents[1])]

import readme_figures as figures  # noqa: E402  (the README block's runs, commands and tables)

ROOT = figures.ROOT
PAGE = ROOT / "docs" / "results.md"
BEGIN, END = "<!-- results:begin (scripts/docs_results.py) -->", "<!-- results:end -->"
DIFFICULTIES = ("easy", "medium", "hard")
#: latency stages of a bench summary, in the order the bench prints them ("segment" is inside "order")
STAGES = (("detect", "detect"), ("order", "order"), ("segment", "segment"), ("ik", "IK"), ("plan", "plan"),
          ("execute_wall", "execute"))
#: packages of the environment record named on the page (all of them are in config.json)
SHOWN_PACKAGES = ("mujoco", "numpy", "torch", "ompl", "mink", "coacd", "gymnasium")


def _pooled(runs) -> dict:
    """The summary of one run group, pooled as README's table pools it."""
    from grare_sim.bench.report import summarize_run

    cfg = dict(runs[0].config, seed=",".join(str(r.config["seed"]) for r in runs))
    return summarize_run(cfg, [e for r in runs for e in r.episodes], errors=[e for r in runs for e in r.errors])


def _pct(num: int, den: int) -> str:
    return f"{100.0 * num / den:.1f} ({num} / {den})" if den else "-"


def _environment(runs) -> list[str]:
    envs = [r.config.get("environment") or {} for r in runs]
    e = envs[0]
    same = all(x == e for x in envs)
    pk = e.get("packages") or {}
    simd = e.get("simd") or {}
    weights = sorted({f"{o} {h}" for r in runs for o, h in (r.config.get("weights") or {}).items()})
    cfg = runs[0].config
    return [f"Environment{'' if same else ' (of the first run; the runs differ)'}: Python {e.get('python', '?')}, "
            + ", ".join(f"{p} {pk[p]}" for p in SHOWN_PACKAGES if p in pk)
            + f"; GL {e.get('gl', '?')}, SIMD numpy {simd.get('numpy', '?')} / torch {simd.get('torch', '?')}; "
            f"lock {e.get('lock', '?')}. Physics {cfg.get('physics', '?')}, weights "
            f"{', '.join(weights) or 'none'}; protocol {cfg.get('protocol', 'episodes')}, detector {cfg['detector']}, "
            f"checkpoint {cfg.get('checkpoint') or 'the default'}, planner {cfg['planner']}, "
            f"GraRe masks {cfg.get('masks', 'own')}, {cfg['max_candidates']} candidates, "
            f"{'noisy' if cfg.get('depth_noise', True) else 'exact'} depth, at most {cfg['max_cycles']} cycles."]


def _per_difficulty(s: dict, orders) -> list[str]:
    lines = ["| difficulty | " + " | ".join(f"CR % {o}" for o in orders) + " | "
             + " | ".join(f"GSR % {o}" for o in orders) + " |", "|---|" + "---|" * (2 * len(orders))]
    for d in DIFFICULTIES:
        rows = [(s["orders"][o].get("per_difficulty") or {}).get(d) for o in orders]
        if not any(rows):
            continue
        lines.append(f"| {d} | " + " | ".join(_pct(r["cleared"], r["episodes"]) if r else "-" for r in rows) + " | "
                     + " | ".join(_pct(r["successes"], r["attempts"]) if r else "-" for r in rows) + " |")
    return lines


def _per_scene(s: dict, orders) -> list[str]:
    lines = ["| scene | difficulty | " + " | ".join(f"GSR % {o}" for o in orders) + " | "
             + " | ".join(f"cleared {o}" for o in orders) + " |", "|---|---|" + "---|" * (2 * len(orders))]
    for idx in sorted(s["scenes"], key=int):
        sc = s["scenes"][idx]
        rows = [sc["orders"].get(o) for o in orders]
        lines.append(f"| {idx} | {sc['difficulty']} | "
                     + " | ".join(_pct(r["successes"], r["attempts"]) if r else "-" for r in rows) + " | "
                     + " | ".join(f"{r['cleared']} / {r['episodes']}" if r else "-" for r in rows) + " |")
    return lines


def _failures(s: dict, orders) -> list[str]:
    kinds = sorted({k for o in orders for k in (s["orders"][o].get("failures") or {})})
    lost = sorted({k for o in orders for k in (s["orders"][o].get("slips_lost_at") or {})})
    lines = ["| order | attempts | " + " | ".join(kinds) + (" | " if kinds else "")
             + " | ".join(f"slips lost at {k}" for k in lost) + (" | " if lost else "")
             + "objects placed / left / pushed out / dropped outside the bins |",
             "|---|---|" + "---|" * (len(kinds) + len(lost) + 1)]
    for o in orders:
        x = s["orders"][o]
        f, sl = x.get("failures") or {}, x.get("slips_lost_at") or {}
        dropped = x["objects_total"] - x["objects_placed"] - x["objects_left"] - x["pushed_out"]
        cells = [str(f.get(k, 0)) for k in kinds] + [str(sl.get(k, 0)) for k in lost]
        lines.append(f"| {o} | {x['attempts']} | " + "".join(c + " | " for c in cells)
                     + f"{x['objects_placed']} / {x['objects_left']} / {x['pushed_out']} / {dropped} "
                     f"of {x['objects_total']} |")
    return lines


def _latency(s: dict, orders) -> list[str]:
    stages = [(k, n) for k, n in STAGES if any(k in s["orders"][o]["latency"] for o in orders)]
    lines = ["| order | LAT | " + " | ".join(n for _, n in stages) + " |", "|---|---|" + "---|" * len(stages)]
    for o in orders:
        lat = s["orders"][o]["latency"]
        lines.append(f"| {o} | {s['orders'][o]['LAT']:.2f} | "
                     + " | ".join(f"{lat[k]['mean']:.3f}" if k in lat and lat[k]["n"] else "-" for k, _ in stages)
                     + " |")
    return lines


def _ranks(s: dict, orders) -> list[str]:
    lines = ["| order | promoted / same / demoted | mean detector rank of the executed grasp | "
             "mean rank under the order | plans | failed plans | retries |", "|---|---|---|---|---|---|---|"]
    for o in orders:
        r, p = s["orders"][o]["rank_shift"], s["orders"][o]["planning"]
        lines.append(f"| {o} | {r['promoted']} / {r['same']} / {r['demoted']} | {r['mean_rank_detector']:.1f} | "
                     f"{r['mean_rank_order']:.1f} | {p['plans']} | {p['failed_plans']} | {p['retries']} |")
    return lines


def group_section(names, command) -> list[str]:
    runs = figures._runs(names)
    if runs:
        seeds = [str(r.config["seed"]) for r in runs]
        title = f"{runs[0].config['suite']}, seed{'s' if len(seeds) > 1 else ''} {', '.join(seeds)}"
    else:
        title = f"results/bench/{names[0]}"
    lines = [f"### {title}", ""] + figures.bench_table(names, command)
    if len(runs) != len(names):
        return lines
    s = _pooled(runs)
    orders = list(s["config"]["orders"])
    if any(s["orders"].get(o) is None for o in orders):
        return lines
    lines += ["", *_environment(runs), "",
              "Per difficulty (the scenes of each grade pooled):", "", *_per_difficulty(s, orders), "",
              "Per scene" + (f" (pooled over the {len(runs)} seeds)" if len(runs) > 1 else "") + ":", "",
              *_per_scene(s, orders), "",
              "Failure kinds and where the objects ended:", "", *_failures(s, orders), "",
              "Latency per executed attempt, mean seconds (LAT = detect + order; segment is inside order):", "",
              *_latency(s, orders), "",
              "The executed grasp's rank and the planning trace:", "", *_ranks(s, orders)]
    return lines


def block() -> str:
    parts = []
    for names, command in figures.BENCH:
        parts += group_section(names, command) + [""]
    for name, command in figures.EVAL:
        parts += [f"### `{command}`", ""] + figures.eval_table(name, command) + [""]
    for names, command in figures.PAIRED:
        parts += [f"### Paired-state: results/bench/{names[0]}", ""] + figures.paired_table(names, command) + [""]
    for name, command in figures.VALIDITY:
        parts += [f"### The two protocols on the same scenes: results/validity/{name}", ""] \
            + figures.validity_table(name, command) + [""]
    return "\n".join([BEGIN, ""] + parts + [END])


def main(argv: list[str]) -> int:
    return figures.rewrite(PAGE, BEGIN, END, block, argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
