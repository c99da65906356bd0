"""The package's layers: its module-level imports form no cycle (imports inside functions are lazy
by design), and no module imports, at any level, from a layer above its own."""

import ast
from pathlib import Path

import bipedbench

ROOT = Path(bipedbench.__file__).parent


def module_graph() -> dict[str, set[str]]:
    """module -> the bipedbench modules it imports at module level (``if`` blocks included)."""
    names = {}
    for path in ROOT.rglob("*.py"):
        parts = ("bipedbench", *path.relative_to(ROOT).with_suffix("").parts)
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph: dict[str, set[str]] = {name: set() for name in names}
    for name, path in names.items():
        body = ast.parse(path.read_text(encoding="utf-8")).body
        nodes = [n for node in body for n in (node.body if isinstance(node, ast.If) else [node])]
        for node in nodes:
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            graph[name] |= {t for t in targets if t in names and t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while (w := stack.pop()) != v:
                comp.append(w)
            if comp:
                found.append(sorted([v, *comp]))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    graph = module_graph()
    assert "bipedbench.reports.html" in graph["bipedbench.app.compare"]  # the walk sees the imports
    assert cycles(graph) == []


#: the package's layers, lowest first: a module may import from its own layer and those below
LAYERS = ("core", "export", "engines", "scenarios", "reports", "analysis", "runner", "studies", "app")
#: (importer, imported) pairs allowed to reach up, with the reason
UPWARD_ALLOWED = {
    ("bipedbench.studies.tuning.tune", "bipedbench.app.argtypes"):
        "its `python -m` entry point parses options as the command line does",
}


def upward_imports() -> list[tuple[str, str, int]]:
    """(importer, imported, line) for every import (lazy ones included, type-checking ones not)
    from a higher layer than the importer's."""
    def layer(module: str) -> int | None:
        parts = module.split(".")
        return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None

    found = []
    for path in ROOT.rglob("*.py"):
        name = ".".join(("bipedbench", *path.relative_to(ROOT).with_suffix("").parts))
        own = layer(name)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                       and ast.unparse(node.test).endswith("TYPE_CHECKING") for n in ast.walk(node)}
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] if node.module != "bipedbench" else [
                    f"bipedbench.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for target in targets:
                up = layer(target) if target.startswith("bipedbench.") else None
                if own is not None and up is not None and up > own \
                        and (name, target) not in UPWARD_ALLOWED:
                    found.append((name, target, node.lineno))
    return found


def test_every_module_is_in_a_layer():
    top = sorted(p.stem for p in ROOT.glob("*.py") if p.stem != "__init__")
    assert top == [], top
    assert sorted(p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()) == sorted(LAYERS)


def test_no_layer_imports_from_above():
    assert upward_imports() == []
