"""README's figures, generated from the stored results under results/ (never typed).

    python scripts/readme_figures.py          # rewrite the block between the figures markers in README.md
    python scripts/readme_figures.py --check  # exit 1 when README.md's block differs from the results

Inputs: ``results/bench/<name>/`` (a bench run directory's config.json, episodes.jsonl and
attempts.jsonl, as ``grare-sim bench`` wrote them, under either protocol), ``results/validity/<name>/``
(``benchmarks/paired_validity.py``'s two run directories) and ``results/eval/<name>.json`` (``grare-sim eval
--json``). Each table names the command that made its results and the lock they were made under.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
README = ROOT / "README.md"
BEGIN, END = "<!-- figures:begin (scripts/readme_figures.py) -->", "<!-- figures:end -->"

#: (results/bench names, command) of the closed-loop tables, in README's order.
BENCH = [
    (["paper10-s0"], "grare-sim bench"),
    ([f"paper10-s{s}" for s in range(601, 606)], "grare-sim bench --seed S  # S = 601 ... 605"),
]
#: (results/eval name, command) of the offline tables (none stored yet in this environment).
EVAL: list = []
#: (results/bench names, command) of the paired-state verdicts (seed picked once, before the run).
PAIRED = [(["paper10-ps-s811"], "grare-sim bench --protocol paired-state --orders detector,grare,oracle --seed 811")]
#: (results/validity name, command) of the two protocols on the same scenes (seed picked once, before the run).
VALIDITY = [("sim100-s812", "python benchmarks/paired_validity.py --suite sim100 --seed 812 "
                            "--out results/validity/sim100-s812")]


def _runs(names):
    from grare_sim.rundir import load_records

    return [load_records(RESULTS / "bench" / n) for n in names if (RESULTS / "bench" / n).is_dir()]


def _interval(p: dict) -> str:
    verdict = "significant" if p["significant"] else "not significant"
    return f"{p['mean']:+.1f} [{p['low']:+.1f}, {p['high']:+.1f}] {verdict}"


def _lock_of(configs) -> str:
    locks = sorted({(c.get("environment") or {}).get("lock") or "?" for c in configs})
    return ", ".join(locks)


def bench_table(names, command) -> list[str]:
    from grare_sim.bench.report import summarize_run

    runs = _runs(names)
    if len(runs) != len(names):
        return [f"(results/bench/{names[0]}... missing: run `{command}` and store the run directories)"]
    cfg = dict(runs[0].config, seed=",".join(str(r.config["seed"]) for r in runs))
    episodes = [e for r in runs for e in r.episodes]
    s = summarize_run(cfg, episodes, errors=[e for r in runs for e in r.errors])
    orders = cfg["orders"]
    o = s["orders"]
    n_err = sum(len(r.errors) for r in runs)
    lines = [f"`{command}` ({cfg['suite']}, seed{'s' if len(runs) > 1 else ''} {cfg['seed']}, "
             f"{len(episodes)} episodes, {n_err} errored; lock {_lock_of([r.config for r in runs])}):", "",
             "| order | GSR % | CR % | MCF | LAT s |", "|---|---|---|---|---|"]
    for name in orders:
        x = o[name]
        lines.append(f"| {name} | {x['GSR']:.1f} ({x['successes']} / {x['attempts']}) | {x['CR']:.0f} "
                     f"({x['cleared']} / {x['episodes']}) | {x['MCF']} | {x['LAT']:.2f} |")
    if len(runs) > 1:
        lines += ["", "| seed | " + " | ".join(f"GSR % {n}" for n in orders) + " | "
                  + " | ".join(f"CR % {n}" for n in orders) + " |", "|---|" + "---|" * (2 * len(orders))]
        for r in runs:
            x = summarize_run(r.config, r.episodes, errors=r.errors)["orders"]
            lines.append(f"| {r.config['seed']} | " + " | ".join(f"{x[n]['GSR']:.1f}" for n in orders) + " | "
                         + " | ".join(f"{x[n]['CR']:.0f}" for n in orders) + " |")
    p = s["paired"]
    for name in orders[1:]:
        q = p[name]
        lines += ["", f"Paired per scene-episode, {name} - {orders[0]} ({p['units']} units, 95 % bootstrap): "
                  f"GSR {_interval(q['GSR'])}, CR {_interval(q['CR'])}, MCF {_interval(q['MCF'])}"]
    return lines


def paired_table(names, command) -> list[str]:
    """A paired-state run: each order's decisions from the shared states, and its difference to the detector's."""
    from grare_sim.bench.report import summarize_run

    runs = _runs(names)
    if len(runs) != len(names):
        return [f"(results/bench/{names[0]} missing: run `{command}` and store the run directory)"]
    r = runs[0]
    s = summarize_run(r.config, r.episodes, errors=r.errors)
    orders, base = list(r.config["orders"]), r.config["orders"][0]
    c = s["cost"]
    lines = [f"`{command}` ({r.config['suite']}, seed {r.config['seed']}, {s['units']} scene-episodes, {s['errors']} "
             f"errored; {c['observations']} observations, {c['decisions']} decisions, {c['executions']} executions; "
             f"lock {_lock_of([r.config])}). Every order decides from the same saved state each cycle:", "",
             f"| order | success % of its decisions | {'difference to ' + base + ', pts [95 %]'} "
             f"| same grasp as {base} |", "|---|---|---|---|"]
    for name in orders:
        x, q = s["orders"][name], s["paired"].get(name)
        if q is not None:
            d = q["success"]
            decided = "significant" if d["low"] > 0 or d["high"] < 0 else "not significant"
        diff = "-" if q is None else f"{d['mean']:+.1f} [{d['low']:+.1f}, {d['high']:+.1f}] {decided}"
        agree = "-" if q is None else f"{100 * q['agreement']:.0f} % ({q['agree']} / {q['either']})"
        lines.append(f"| {name} | {x['GSR']:.1f} ({x['successes']} / {x['attempts']}) | {diff} | {agree} |")
    f = s["followed"]
    lines += ["", f"The followed branch (a seeded draw among the orders each cycle, a mix of their choices): GSR "
              f"{f['GSR']:.1f} % ({f['successes']} / {f['attempts']}), MCF {f['MCF']}. CR is the episodes protocol's "
              "figure and is not measured here."]
    return lines


def validity_table(name, command) -> list[str]:
    out = RESULTS / "validity" / name
    if not all((out / p).is_dir() for p in ("episodes", "paired-state")):
        return [f"(results/validity/{name} missing: run `{command}`)"]
    import importlib.util

    spec = importlib.util.spec_from_file_location("paired_validity", ROOT / "benchmarks" / "paired_validity.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return [f"`{command}`: both protocols on the same scenes and seed (worker wall time summed over episodes):",
            "", "```text", *mod.table(out), "```"]


def eval_table(name, command) -> list[str]:
    path = RESULTS / "eval" / f"{name}.json"
    if not path.is_file():
        return [f"(results/eval/{name}.json missing: run `{command}`)"]
    data = json.loads(path.read_text())
    orders = list(data["average"])
    lines = [f"`{command}` (lock {(data.get('environment') or {}).get('lock', '?')}); AP in percent under the "
             f"official evaluator's labels, AP[pad] under the 2F-85 pad labels:", "",
             "| split | " + " | ".join(f"{o} AP / AP[pad]" for o in orders) + " |",
             "|---|" + "---|" * len(orders)]
    for res in data["suites"]:
        ap = res["orders"]
        lines.append(f"| {res['suite']} | " + " | ".join(f"{ap[o]['AP']:.1f} / {ap[o]['AP[pad]']:.1f}"
                                                         for o in orders) + " |")
    lines.append("| Average | " + " | ".join(f"{data['average'][o]['AP']:.1f}" for o in orders) + " |")
    for o, q in (data.get("paired_average") or {}).items():
        if isinstance(q, dict) and "AP" in q:
            lines += ["", f"Paired per scene, {o} - detector AP: {_interval(q['AP'])}"]
    return lines


def block() -> str:
    parts = []
    for names, command in BENCH:
        parts += bench_table(names, command) + [""]
    for name, command in EVAL:
        parts += eval_table(name, command) + [""]
    for names, command in PAIRED:
        parts += paired_table(names, command) + [""]
    for name, command in VALIDITY:
        parts += validity_table(name, command) + [""]
    return "\n".join([BEGIN, ""] + parts + [END])


def rewrite(path: Path, begin: str, end: str, make_block, argv: list[str]) -> int:
    """Replace the text between ``begin`` and ``end`` in ``path`` with ``make_block()``; ``--check`` only compares."""
    name = path.relative_to(ROOT)
    text = path.read_text()
    if begin not in text or end not in text:
        print(f"{name} lacks the markers {begin!r} ... {end!r}", file=sys.stderr)
        return 2
    head, rest = text.split(begin, 1)
    new = head + make_block() + rest.split(end, 1)[1]
    if "--check" in argv:
        if new != text:
            print(f"{name} differs from results/: run python scripts/{Path(sys.argv[0]).name}", file=sys.stderr)
            return 1
        print(f"{name} matches results/")
        return 0
    path.write_text(new)
    print(f"wrote {name} from results/")
    return 0


def main(argv: list[str]) -> int:
    return rewrite(README, BEGIN, END, block, argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
