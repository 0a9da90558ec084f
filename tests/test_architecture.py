"""Data flows one way: source -> pipeline -> decisions.  The camera models, the texture features,
the feature selection and the walnut pipeline modules never import the simulators (not even lazily);
neither do the X-ray inspection and rig calibration library modules.  No foodvision module takes part in
an import cycle, whether its imports are at the top of the module or inside a function."""

import ast
import functools
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "foodvision"
STRICT = sorted([*(SRC / "camera").glob("*.py"), *(SRC / "texture").glob("*.py"), *(SRC / "selection").glob("*.py"),
                 *(SRC / "walnut" / n for n in ("labels.py", "protocol.py", "model.py", "segmentation.py",
                                                  "_kernels.py")),
                 # the physics the twin will render with, and the door to a real line: camera stack,
                 # batch cluster (command lines excepted, which may drive the twin)
                 *(SRC / "physics").glob("*.py"),
                 *(p for pkg in ("acquire", "cluster") for p in (SRC / pkg).glob("*.py") if p.name != "cli.py")])

#: The X-ray inspection and rig calibration library modules: every module of the two packages but their
#: command lines (``cli.py``) and the demo sections (``_demo.py``), which drive the digital twin.
PIPELINE_WITHOUT_SIM = sorted(p for pkg in ("xray", "rig") for p in (SRC / pkg).glob("*.py")
                              if p.name not in ("cli.py", "_demo.py"))

#: Import cycles allowed while they are being removed; each is the set of the modules of one cycle.
#: Empty: foodvision has no import cycle.  An entry here lets that exact cycle pass; a cycle that is
#: gone must be removed from this list (see ``test_known_cycles_still_exist``).
KNOWN_CYCLES: list[frozenset[str]] = []


def _imports(path: Path) -> list[str]:
    mods = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            mods += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            mods.append(node.module)
    return mods


def _module_name(path: Path, src: Path = SRC) -> str:
    parts = list(path.relative_to(src.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules(src: Path = SRC) -> dict[str, Path]:
    """Every module of the package ``src`` by dotted name (packages by their ``__init__.py``)."""
    return {_module_name(p, src): p for p in sorted(src.rglob("*.py"))}


def _resolve(importer: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module name of a ``from ... import`` (relative imports resolved against the importer)."""
    if not node.level:
        return node.module or ""
    base = importer.split(".") if is_package else importer.split(".")[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


@functools.cache
def _import_graph(src: Path = SRC) -> dict[str, dict[str, int]]:
    """``{module: {imported foodvision module: line}}`` from the AST of every module of ``src``.

    Imports anywhere in a module count (top level, inside functions, under ``if``); ``from a.b import c``
    is an edge to ``a.b.c`` when that is a module, else to ``a.b``.  A module importing its own parent
    package (``foodvision.xray.detection`` -> ``foodvision.xray``) is no edge: Python runs the package's
    ``__init__`` first, whatever the order.
    """
    mods = _modules(src)
    graph: dict[str, dict[str, int]] = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        edges: dict[str, int] = {}
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(name, is_pkg, node)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            for t in targets:
                while t and t not in mods:  # "import foodvision.x.y" of a name inside a module: the module
                    t = t.rpartition(".")[0]
                if t and t != name and not name.startswith(t + "."):
                    edges.setdefault(t, node.lineno)
        graph[name] = edges
    return graph


def _cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each as a sorted list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _one_cycle(graph: dict[str, dict[str, int]], component: list[str]) -> list[str]:
    """A closed path ``a -> b -> ... -> a`` through the first module of ``component`` (breadth first)."""
    members = set(component)
    start = component[0]
    prev: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v]):
                if w not in members:
                    continue
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    return [start, *reversed(path[:-1]), start]
                if w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    return component


def _describe(graph, cycle: list[str]) -> str:
    mods = _modules()
    steps = [f"{a} ({mods[a].relative_to(SRC.parent)}:{graph[a][b]})" for a, b in zip(cycle, cycle[1:])]
    return " -> ".join(steps + [cycle[-1]])


@pytest.mark.parametrize("path", STRICT, ids=lambda p: str(p.relative_to(SRC)))
def test_module_never_imports_the_simulators(path):
    assert path.exists()
    assert not [m for m in _imports(path) if m.startswith("foodvision.sim")]


def _path_to(graph: dict[str, dict[str, int]], start: str, wanted) -> list[str] | None:
    """The shortest import chain from ``start`` to a module for which ``wanted(name)`` holds (breadth first)."""
    prev = {start: None}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph.get(v, {})):
                if w in prev:
                    continue
                prev[w] = v
                if wanted(w):
                    chain = [w]
                    while prev[chain[-1]] is not None:
                        chain.append(prev[chain[-1]])
                    return chain[::-1]
                nxt.append(w)
        frontier = nxt
    return None


@pytest.mark.parametrize("path", PIPELINE_WITHOUT_SIM, ids=lambda p: str(p.relative_to(SRC)))
def test_inspection_and_calibration_modules_never_import_the_simulators(path):
    """xray/ and rig/ see only sources (recordings, the live twin passed in), never the simulator itself,
    neither directly nor through another foodvision module."""
    graph = _import_graph()
    chain = _path_to(graph, _module_name(path), lambda m: m == "foodvision.sim" or m.startswith("foodvision.sim."))
    assert chain is None, f"{path.relative_to(SRC.parent)} imports the simulator: " + " -> ".join(
        f"{a} (line {graph[a][b]})" for a, b in zip(chain, chain[1:])) + f" -> {chain[-1]}"


def test_walnut_dataset_imports_the_generator_only_inside_synthesize():
    tree = ast.parse((SRC / "walnut" / "dataset.py").read_text())
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert not [n for n in top if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("foodvision.sim")]


def test_no_import_cycles():
    graph = _import_graph()
    assert len(graph) > 50 and sum(map(len, graph.values())) > 100  # the graph was really built
    found = [c for c in _cycles(graph) if frozenset(c) not in KNOWN_CYCLES]
    assert not found, "import cycle(s) among foodvision modules:\n" + "\n".join(
        _describe(graph, _one_cycle(graph, c)) for c in found)


def test_known_cycles_still_exist():
    """An allowance in KNOWN_CYCLES for a cycle that has been removed must go too."""
    current = {frozenset(c) for c in _cycles(_import_graph())}
    stale = [sorted(c) for c in KNOWN_CYCLES if c not in current]
    assert not stale, f"these cycles are gone: remove them from KNOWN_CYCLES in {Path(__file__).name}: {stale}"


def test_cycle_finder_finds_a_cycle_and_names_its_lines():
    """The detector itself: a three-module cycle with a tail, and a chain to a forbidden module."""
    graph = {"p.a": {"p.b": 3}, "p.b": {"p.c": 7}, "p.c": {"p.a": 12, "p.d": 2}, "p.d": {}}
    assert _cycles(graph) == [["p.a", "p.b", "p.c"]]
    assert _one_cycle(graph, ["p.a", "p.b", "p.c"]) == ["p.a", "p.b", "p.c", "p.a"]
    assert _cycles({"p.a": {"p.b": 1}, "p.b": {}}) == []
    assert _path_to(graph, "p.a", lambda m: m == "p.d") == ["p.a", "p.b", "p.c", "p.d"]
    assert _path_to(graph, "p.d", lambda m: m == "p.a") is None


def test_import_graph_resolves_relative_and_local_imports(tmp_path):
    """Relative imports (``from . import x``, ``from ..y import z``) and imports inside functions are edges."""
    pkg = tmp_path / "foodvision"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("from . import one\n")
    (pkg / "sub" / "one.py").write_text("def f():\n    from ..two import g\n    return g\n")
    (pkg / "two.py").write_text("import foodvision.sub.one as one\n\ndef g():\n    return one\n")
    graph = _import_graph(pkg)
    assert graph["foodvision.sub"] == {"foodvision.sub.one": 1}
    assert graph["foodvision.sub.one"] == {"foodvision.two": 2}
    assert graph["foodvision.two"] == {"foodvision.sub.one": 1}
    assert _cycles(graph) == [["foodvision.sub.one", "foodvision.two"]]
