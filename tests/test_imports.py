"""The dependency picture of grare_sim, read from the source (AST), nothing imported.

Every ``import`` counts, module-level or inside a function (a lazy import is
still a dependency), except under ``if TYPE_CHECKING:``. An import of ``a.b.c`` is an edge to the most specific
grare_sim module it names; the implicit import of parent packages is not.
"""

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "grare_sim"

#: Layers that must stay out of every cycle.
LAYERS = ("grare_sim.geometry", "grare_sim.grasps", "grare_sim.rerank", "grare_sim.perception", "grare_sim.planning",
          "grare_sim.detectors.antipodal", "grare_sim.detectors.cgn", "grare_sim.detectors.common")


def _modules() -> dict:
    mods = {}
    for p in PKG.rglob("*.py"):
        parts = list(p.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


MODULES = _modules()


def _resolve(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _runtime_nodes(tree):
    """Every node except those under ``if TYPE_CHECKING:`` (never executed)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            test = getattr(child, "test", None) if isinstance(child, ast.If) else None
            if test is not None and getattr(test, "id", getattr(test, "attr", None)) == "TYPE_CHECKING":
                todo.extend(child.orelse)
                continue
            todo.append(child)


def _imports(module: str, path: Path) -> set:
    pkg = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in _runtime_nodes(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {_resolve(a.name) for a in node.names if a.name.split(".")[0] == "grare_sim"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(pkg.split(".")[: len(pkg.split(".")) - node.level + 1] + [node.module or ""]).rstrip(".")
            else:
                base = node.module or ""
            if base.split(".")[0] != "grare_sim":
                continue
            for a in node.names:
                full = f"{base}.{a.name}"
                out.add(full if full in MODULES else _resolve(base))
    out.discard(None)
    out.discard(module)
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _reach(start: str) -> set:
    seen, todo = set(), [start]
    while todo:
        for w in GRAPH[todo.pop()]:
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


def _cycles(graph=None) -> list:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    graph = GRAPH if graph is None else graph
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = set()
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.add(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(comp)
    return out


def _in_layers(m: str) -> bool:
    return any(m == p or m.startswith(p + ".") for p in LAYERS)


def test_type_checking_imports_do_not_count():
    tree = ast.parse("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import grare_sim.bench.run\n"
                     "else:\n    import grare_sim.cli\ndef f():\n    import grare_sim.errors\n")
    names = {a.name for n in _runtime_nodes(tree) if isinstance(n, ast.Import) for a in n.names}
    assert names == {"grare_sim.cli", "grare_sim.errors"}


def test_the_graph_is_read():
    assert {"grare_sim.geometry.pointcloud", "grare_sim.perception.masks"} <= GRAPH["grare_sim.rerank.inputs"]
    assert "grare_sim.geometry.pointcloud" in GRAPH["grare_sim.detectors.antipodal"]  # relative import


def test_cycles_are_found():
    toy = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e2"}, "e2": {"e"}}
    assert sorted(map(sorted, _cycles(toy))) == [["a", "b", "c"], ["e", "e2"]]


def test_the_planner_imports_nothing_from_rerank():
    for m in (m for m in MODULES if m.startswith("grare_sim.planning")):
        bad = sorted(x for x in _reach(m) if x.startswith("grare_sim.rerank"))
        assert not bad, f"{m} reaches {bad}"


def test_geometry_is_below_everything():
    for m in (m for m in MODULES if m.startswith("grare_sim.geometry")):
        assert all(x.startswith("grare_sim.geometry") for x in _reach(m)), f"{m} imports {sorted(_reach(m))}"


def test_detectors_do_not_import_each_other():
    for m in ("grare_sim.detectors.cgn", "grare_sim.detectors.antipodal"):
        other = {"grare_sim.detectors.cgn": "grare_sim.detectors.antipodal"}.get(m, "grare_sim.detectors.cgn")
        assert other not in GRAPH[m]


def test_checkpoint_and_train_do_not_import_each_other():
    assert "grare_sim.rerank.train" not in _reach("grare_sim.rerank.checkpoint")
    assert "grare_sim.rerank.checkpoint" in GRAPH["grare_sim.rerank.train"]


def test_no_cycle_touches_the_layers():
    bad = [sorted(c) for c in _cycles() if any(_in_layers(m) for m in c)]
    assert not bad, f"import cycles through geometry / rerank / perception / planning / detectors: {bad}"


def test_no_import_cycles():
    cycles = [sorted(c) for c in _cycles()]
    assert not cycles, f"import cycles among grare_sim modules: {cycles}"


def _package(m: str) -> str:
    """The package a module belongs to: ``grare_sim.X`` for ``grare_sim.X.Y...``; a top-level module is its own."""
    return ".".join(m.split(".")[:2])


PACKAGE_GRAPH = {}
for _m, _deps in GRAPH.items():
    PACKAGE_GRAPH.setdefault(_package(_m), set()).update(_package(d) for d in _deps if _package(d) != _package(_m))


def test_packages_form_a_dag():
    cycles = [sorted(c) for c in _cycles(PACKAGE_GRAPH)]
    why = {(a, b): sorted((m, d) for m, ds in GRAPH.items() for d in ds if _package(m) == a and _package(d) == b)[:3]
           for c in cycles for a in c for b in PACKAGE_GRAPH[a] if b in c}
    assert not cycles, f"package cycles {cycles}; edges: {why}"


def test_the_package_graph_is_read():
    assert "grare_sim.perception" in PACKAGE_GRAPH["grare_sim.rerank"]
    assert "grare_sim.grasps" in PACKAGE_GRAPH["grare_sim.labels"]
    toy = {"a": {"b"}, "b": {"a"}}
    assert _cycles(toy)


def test_the_low_layers_stay_low():
    # the grasp rules, the mask interface and the gripper's margins sit below what uses them
    assert not _reach("grare_sim.grasps") - {"grare_sim.types", "grare_sim.errors"}
    for low, high in (("grare_sim.labels", "grare_sim.loop"), ("grare_sim.perception", "grare_sim.rerank"),
                      ("grare_sim.detectors", "grare_sim.labels"), ("grare_sim.loop", "grare_sim.bench"),
                      ("grare_sim.metrics", "grare_sim.bench"), ("grare_sim.viz", "grare_sim.bench")):
        bad = sorted(x for m in MODULES if _package(m) == low for x in _reach(m) if _package(x) == high)
        assert not bad, f"{low} reaches {high}: {bad}"


#: "No module over about 400 lines" (issue #15): a module that grows past this is split by concern.
MAX_LINES = 400


def test_no_module_over_the_size_limit():
    sizes = {m: len(p.read_text().splitlines()) for m, p in MODULES.items()}
    big = sorted((n, m) for m, n in sizes.items() if n > MAX_LINES)
    assert not big, f"modules over {MAX_LINES} lines: {big}"
