"""The import graph of app/, core/, storage/ and sim/ has no cycle, lazy imports included; the
layers import only downwards (docs/architecture.md) and each part of app/ only what its package
docstring allows. The graph is read from the source with `ast`, so an import inside a function or
under TYPE_CHECKING counts as much as one at the top.

An edge goes to the module an import names (`import a.b` and `from a import b`, b a module: a.b;
`from a.b import name`: a.b). Importing a.b also runs a/__init__.py first, but that implicit edge is
left out: with it, every package whose __init__ re-exports one of its modules would be a cycle."""
from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "core", "storage", "sim")
MAX_TOP_LEVEL = 10  # modules at app/'s top level; the rest of app/ lives in packages by what it holds
# What each part of app/ may import of the other parts, as its docstring says: a module, or a package
# and everything in it. Within a part anything goes; a new part of app/ must be added here.
MAY_IMPORT = {
    "app.config": ("app.robot.target",),
    "app.assembly": ("app.robot",),
    "app.robot": (),
    "app.runs": ("app.config", "app.assembly", "app.api.bus", "app.api.public", "app.api.schemas", "app.viz.remote",
                 "app.robot"),
    "app.viz": ("app.runs.messages", "app.runs.trajectories"),
    "app.reproduce": ("app.assembly", "app.runs.messages", "app.runs.recorder", "app.runs.trajectories"),
    "app.api": ("app.config", "app.runs", "app.viz"),
    "app.commands": ("app",),
}


def _modules(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    """Every module of `packages` under `root` by its dotted name (a package by its own name)."""
    found = {}
    for package in packages:
        for path in (root / package).rglob("*.py"):
            parts = path.relative_to(root).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def import_graph(root: Path, packages: tuple[str, ...] = PACKAGES) -> nx.DiGraph:
    """Modules of `packages` and an edge from each to every one of them it imports, anywhere in it."""
    modules = _modules(root, packages)

    def known(name: str) -> str | None:  # the module `name` is, or the deepest one it lies in
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = nx.DiGraph()
    for name, path in modules.items():
        graph.add_node(name)
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([node.module] if node.module else []))
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                           for alias in node.names]
            else:
                continue
            for target in filter(None, map(known, targets)):
                if target != name:
                    graph.add_edge(name, target)
    return graph


def test_no_import_cycle_in_app_core_storage_sim():
    graph = import_graph(ROOT)
    assert graph.number_of_nodes() > 100  # the packages were found and read
    cycles = [" -> ".join([*cycle, cycle[0]]) for cycle in nx.simple_cycles(graph)]
    assert cycles == [], "import cycles:\n" + "\n".join(sorted(cycles, key=len)[:20])


def test_the_graph_finds_a_cycle_closed_by_a_lazy_import(tmp_path):
    """The check above can fail: a cycle whose closing import sits inside a function, made relative."""
    (tmp_path / "pkg" / "sub").mkdir(parents=True)
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "sub" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "a.py").write_text("from pkg.sub import b\n")
    (tmp_path / "pkg" / "sub" / "b.py").write_text("def f():\n    from ..a import thing\n")
    (tmp_path / "pkg" / "sub" / "c.py").write_text("from . import b\nfrom .b import f\n")
    graph = import_graph(tmp_path, ("pkg",))
    assert sorted(graph.edges) == [("pkg.a", "pkg.sub.b"), ("pkg.sub.b", "pkg.a"), ("pkg.sub.c", "pkg.sub.b")]
    assert [sorted(c) for c in nx.simple_cycles(graph)] == [["pkg.a", "pkg.sub.b"]]


def test_layers_import_only_downwards():
    """sim imports none of ours, storage none, core only sim's data container; app may import them all."""
    graph = import_graph(ROOT)
    upward = {(a, b) for a, b in graph.edges
              if (a.split(".")[0], b.split(".")[0]) in {("sim", "core"), ("sim", "storage"), ("sim", "app"),
                                                        ("storage", "core"), ("storage", "sim"), ("storage", "app"),
                                                        ("core", "storage"), ("core", "app")}}
    assert upward == set()
    assert {b for a, b in graph.edges if a.startswith("core") and b.startswith("sim")} == {"sim.dataset"}


def _within(module: str, names: tuple[str, ...]) -> bool:
    return any(module == name or module.startswith(name + ".") for name in names)


def test_each_part_of_app_imports_only_what_its_docstring_allows():
    graph = import_graph(ROOT)
    part = {m: max((p for p in MAY_IMPORT if _within(m, (p,))), key=len, default=None)
            for m in graph.nodes if m.startswith("app.")}
    assert [m for m, p in part.items() if p is None] == []
    stray = sorted((a, b) for a, b in graph.edges
                   if a in part and b in part and part[a] != part[b] and not _within(b, MAY_IMPORT[part[a]]))
    assert stray == []


def test_app_keeps_at_most_ten_top_level_modules():
    top = sorted(p.name for p in (ROOT / "app").glob("*.py") if p.name != "__init__.py")
    assert len(top) <= MAX_TOP_LEVEL, f"{len(top)} modules at app/'s top level: {top}"
