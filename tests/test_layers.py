"""The dependency rule of docs/ARCHITECTURE.md, checked on the import graph.

The graph is read with :mod:`ast` from every module of the project's packages
(nothing is imported to build it). Each import is one of three kinds, counted
separately:

- ``top``: at module level (runs when the module is imported);
- ``function``: inside a function or method (runs when it is called; still a
  dependency, and still part of a cycle);
- ``type_checking``: inside ``if TYPE_CHECKING:`` (never runs; mypy only).

Rules:

1. No import cycle between modules, counting top-level and function-level
   imports (``TYPE_CHECKING`` imports are exempt: they never execute).
2. The kernel (:mod:`teleop.core`, :mod:`teleop.protocol`) imports nothing else
   of the project: ``teleop.core`` only itself; ``teleop.protocol`` only
   itself and ``teleop.core``. All three kinds count.
3. Outside ``teleop/`` (haptics, detection, plant, sim_plant), the only parts
   of teleop imported are the kernel. All three kinds count: a type named in a
   signature is a dependency of the interface, even if it is never imported at
   run time.
4. The real-time runtime — ``fracture-teleop slave`` and ``master`` (their CLI
   modules and nodes), ``plant/`` and ``haptics/`` devices — reaches no study
   module (:data:`STUDIES`: the simulator, lockstep sessions, campaigns,
   training, evaluation, datasets, experiments, reports, plots) through
   top-level or function-level imports; and the running processes, measured
   from outside with ``PYTHONPROFILEIMPORTTIME=1``, load none of them.

Run ``python tests/test_layers.py [ROOT]`` to print the measurements (edges by
kind, cross-package imports of teleop internals, cycles) for any checkout.
"""

from __future__ import annotations

import ast
import sys
import warnings
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.support.node_imports import NodeImports, importers, run_chain

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("teleop", "haptics", "detection", "plant", "sim_plant")
KERNEL = ("teleop.core", "teleop.protocol")
#: what each kernel package may import of the project (besides itself)
KERNEL_ALLOWED = {"teleop.core": ("teleop.core",), "teleop.protocol": ("teleop.protocol", "teleop.core")}
#: Imports of teleop internals from outside teleop that are known and scheduled to go
#: (issue 11, phase 2). Each entry is (importer, imported); the test fails if one
#: disappears without being removed from here, so the list can only shrink.
KNOWN_OUTSIDE_EXCEPTIONS: frozenset[tuple[str, str]] = frozenset()


#: the studies layer: may import anything; the real-time runtime never imports it
STUDIES = ("sim_plant", "teleop.studies", "teleop.training", "teleop.cli_stability", "teleop.cli_simulate",
           "teleop.cli_campaign", "teleop.cli_train", "teleop.cli_evaluate", "teleop.cli_demo",
           "teleop.rig_processes",
           "detection.evaluation", "detection.datasets", "detection.plotting", "detection.cli_evaluate",
           "detection.cli_sweep")
#: the modules the running slave and master start from
RUNTIME_ROOTS = ("teleop.cli_slave", "teleop.cli_master", "teleop.node_slave", "teleop.node_master")
#: module-name words of study code, wherever it lives
STUDY_WORDS = ("session", "studies", "study", "evaluation", "dataset", "experiment", "report", "plot", "campaign",
               "training")


@dataclass(frozen=True, slots=True)
class Edge:
    importer: str  #: dotted module name of the importing module
    imported: str  #: dotted module name of the imported project module
    kind: str  #: "top", "function" or "type_checking"
    line: int


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules(root: Path = ROOT) -> dict[str, Path]:
    """Dotted name -> file of every module of the project's packages."""
    out: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            out[module_name(root, path)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> Iterator[tuple[ast.Import | ast.ImportFrom, str]]:
    """Every import statement with its kind, walking the tree with its context."""

    def walk(node: ast.AST, kind: str) -> Iterator[tuple[ast.Import | ast.ImportFrom, str]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child, kind
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                yield from walk(child, "function" if kind == "top" else kind)
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for stmt in child.body:
                    yield from walk(ast.Module(body=[stmt], type_ignores=[]), "type_checking")
                for stmt in child.orelse:
                    yield from walk(ast.Module(body=[stmt], type_ignores=[]), kind)
            else:
                yield from walk(child, kind)

    yield from walk(tree, "top")


def _resolve(importer: str, is_package: bool, node: ast.Import | ast.ImportFrom,
             modules: Iterable[str]) -> list[str]:
    """The project modules an import statement loads (the most specific existing module per name)."""
    known = set(modules)
    targets: list[str] = []
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            pkg = importer.split(".") if is_package else importer.split(".")[:-1]
            pkg = pkg[: len(pkg) - (node.level - 1)]
            base = ".".join(pkg + ([base] if base else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
    for name in names:
        parts = name.split(".")
        while parts and ".".join(parts) not in known:
            parts.pop()
        if parts:
            targets.append(".".join(parts))
    return list(dict.fromkeys(targets))


def import_graph(root: Path = ROOT) -> list[Edge]:
    modules = project_modules(root)
    edges: list[Edge] = []
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node, kind in _imports(tree):
            for target in _resolve(name, path.name == "__init__.py", node, modules):
                if target != name:
                    edges.append(Edge(name, target, kind, node.lineno))
    return edges


def within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def cycles(edges: Iterable[Edge], kinds: tuple[str, ...] = ("top", "function")) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), over edges of ``kinds``."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        if e.kind in kinds:
            graph.setdefault(e.importer, set()).add(e.imported)
            graph.setdefault(e.imported, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0

    def strongconnect(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return out


def outside_teleop_internals(edges: Iterable[Edge]) -> list[Edge]:
    """Imports of teleop's non-kernel modules from the other packages."""
    return [e for e in edges
            if not within(e.importer, "teleop") and within(e.imported, "teleop")
            and not any(within(e.imported, k) for k in KERNEL)]


def kernel_violations(edges: Iterable[Edge]) -> list[Edge]:
    bad = []
    for e in edges:
        for pkg, allowed in KERNEL_ALLOWED.items():
            if within(e.importer, pkg) and not any(within(e.imported, a) for a in allowed):
                bad.append(e)
    return bad


def reachable(edges: Iterable[Edge], roots: Iterable[str], kinds: tuple[str, ...] = ("top", "function")
              ) -> dict[str, Edge | None]:
    """Every module reachable from ``roots`` over edges of ``kinds``, with the edge that first reached it."""
    graph: dict[str, list[Edge]] = {}
    for e in edges:
        if e.kind in kinds:
            graph.setdefault(e.importer, []).append(e)
    seen: dict[str, Edge | None] = {r: None for r in roots}
    todo = list(roots)
    while todo:
        v = todo.pop()
        for e in graph.get(v, ()):
            if e.imported not in seen:
                seen[e.imported] = e
                todo.append(e.imported)
    return seen


def _chain(seen: dict[str, Edge | None], module: str) -> str:
    out = [module]
    while (e := seen[out[-1]]) is not None:
        out.append(f"{e.importer}:{e.line}")
    return " <- ".join(out)


def _fmt(edges: Iterable[Edge]) -> str:
    return "\n".join(f"  {e.importer}:{e.line} -> {e.imported} ({e.kind})" for e in edges)


# ---------------------------------------------------------------------------
# the rules
# ---------------------------------------------------------------------------
EDGES = import_graph()


def test_the_graph_sees_the_project() -> None:
    kinds = Counter(e.kind for e in EDGES)
    # a parser that silently found nothing would pass every rule below
    assert len(project_modules()) > 140
    assert kinds["top"] > 300 and kinds["function"] > 50 and kinds["type_checking"] > 0, kinds
    assert Edge("teleop.protocol.heartbeat", "teleop.protocol.messages", "top", 13) in EDGES


def test_no_import_cycle_counting_function_level_imports() -> None:
    found = cycles(EDGES)
    assert not found, "import cycles (top-level and function-level imports):\n" + "\n".join(
        "  " + " <-> ".join(c) for c in found)


def test_the_kernel_imports_nothing_else_of_the_project() -> None:
    bad = kernel_violations(EDGES)
    assert not bad, "teleop.core may import only itself, teleop.protocol only itself and teleop.core:\n" + _fmt(bad)


def test_outside_teleop_only_the_kernel_is_imported() -> None:
    found = outside_teleop_internals(EDGES)
    unexpected = [e for e in found if (e.importer, e.imported) not in KNOWN_OUTSIDE_EXCEPTIONS]
    assert not unexpected, ("outside teleop/ only teleop.core and teleop.protocol may be imported:\n"
                            + _fmt(unexpected))
    stale = KNOWN_OUTSIDE_EXCEPTIONS - {(e.importer, e.imported) for e in found}
    assert not stale, f"remove from KNOWN_OUTSIDE_EXCEPTIONS (no longer imported): {sorted(stale)}"


def test_the_runtime_reaches_no_study_module() -> None:
    roots = [*RUNTIME_ROOTS, *(m for m in project_modules() if (within(m, "plant") or within(m, "haptics"))
                                and ".cli_" not in m)]
    seen = reachable(EDGES, roots)
    bad = [m for m in seen if any(within(m, s) for s in STUDIES)]
    assert not bad, "the real-time runtime imports study modules:\n" + "\n".join("  " + _chain(seen, m) for m in bad)


@pytest.fixture(scope="module")
def running_nodes() -> NodeImports:
    got = run_chain(seconds=2.0)
    if not got.enabled:  # a loaded host: the startup imports are measured all the same
        warnings.warn("the chain never reached FOLLOWING; imports measured up to the master's wait", stacklevel=1)
    return got


def _study_like(module: str) -> bool:
    return (module.split(".")[0] in ("teleop", "haptics", "detection", "plant", "sim_plant")
            and (any(within(module, s) for s in STUDIES) or any(w in module for w in STUDY_WORDS)))


@pytest.mark.multiprocess  # the real rig, slave and master (running_nodes)
@pytest.mark.parametrize("node", ["slave", "master"])
def test_the_running_node_loads_no_study_module(running_nodes: NodeImports, node: str) -> None:
    """``fracture-teleop slave`` / ``master`` as real processes: no simulator, session, study, evaluation,
    dataset, experiment, report or plot module of the project is loaded."""
    loaded = getattr(running_nodes, node)
    assert "teleop.node_" + node in loaded  # the node really ran (the measurement is not of a parser error)
    bad = sorted({m for m in loaded if _study_like(m)})
    assert not bad, f"the running {node} loaded {bad}"


@pytest.mark.multiprocess  # the real rig, slave and master (running_nodes)
@pytest.mark.parametrize("node", ["slave", "master"])
def test_the_running_node_loads_neither_matplotlib_nor_python_control(running_nodes: NodeImports, node: str) -> None:
    """Neither node loads matplotlib, nor python-control (whose package imports matplotlib when it is
    imported, control 0.10): the slave proves stability on numpy and scipy (teleop.slave.stability)."""
    err = getattr(running_nodes, node + "_stderr")
    for library in ("matplotlib", "control"):
        tops = importers(err, library)
        assert not tops, f"the running {node} loaded {library} under {sorted(tops)}"


def main(argv: list[str]) -> int:
    root = Path(argv[1]).resolve() if len(argv) > 1 else ROOT
    edges = import_graph(root)
    print(f"{root}: {len(project_modules(root))} modules, edges by kind {dict(Counter(e.kind for e in edges))}")
    out = outside_teleop_internals(edges)
    print(f"imports of teleop internals from outside teleop: {len(out)} "
          f"(statements; {len({(e.importer, e.imported) for e in out})} distinct module pairs)")
    print(_fmt(out))
    cyc = cycles(edges)
    print(f"cycles (top+function): {len(cyc)}")
    for c in cyc:
        print("  " + " <-> ".join(c))
    print(f"cycles (top only): {len(cycles(edges, ('top',)))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
