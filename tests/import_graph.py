"""The project's import graph read from its source (ast), for the architecture tests.

Run as a script on any checkout to print its counts::

    python tests/import_graph.py [ROOT]

Folders map to modules as ``pyproject.toml`` maps them (``ingest/`` is ``mocapdb.ingest``).
Layers, bottom up (a module may import a lower layer, or its own group):

    0  mocapdb.errors, mocapdb.sql
    1  mocapdb.kernels
    2  mocapdb.ingest, mocapdb.models, mocapdb.udfs
    3  mocapdb.corpus, mocapdb.writer_lock, mocapdb.stored, mocapdb.artifacts, mocapdb.plots
    4  mocapdb.pipeline
    5  mocapdb.viewer
    6  mocapdb.cli
    7  mocapdb (the package's __init__), mocapdb.__main__, mocapdb.launch
"""

from __future__ import annotations

import ast
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

FOLDERS = {
    "mocapdb": "mocapdb",
    "ingest": "mocapdb.ingest",
    "kernels": "mocapdb.kernels",
    "udfs": "mocapdb.udfs",
    "models": "mocapdb.models",
    "sql": "mocapdb.sql",
}
LAYERS = [
    (0, "errors", ("mocapdb.errors", "mocapdb.sql")),
    (1, "kernels", ("mocapdb.kernels",)),
    (2, "ingest", ("mocapdb.ingest",)),
    (2, "models", ("mocapdb.models",)),
    (2, "udfs", ("mocapdb.udfs",)),
    (
        3,
        "glue",
        (
            "mocapdb.corpus",
            "mocapdb.writer_lock",
            "mocapdb.stored",
            "mocapdb.artifacts",
            "mocapdb.plots",
        ),
    ),
    (4, "pipeline", ("mocapdb.pipeline",)),
    (5, "viewer", ("mocapdb.viewer",)),
    (6, "cli", ("mocapdb.cli",)),
    (7, "top", ("mocapdb.__main__", "mocapdb.launch", "mocapdb")),
]
# A statement in a product string: a keyword that starts one and a keyword that must follow.
SQL_TEXT = re.compile(
    r"\b(SELECT|INSERT|DELETE|UPDATE|CREATE|DROP|ALTER|COPY|ATTACH)\b[\s\S]*"
    r"\b(FROM|INTO|TABLE|VIEW|SET|WHERE|TO)\b"
)


@dataclass
class Module:
    name: str
    path: Path
    imports: list[tuple[str, int, bool]] = field(default_factory=list)  # (target, line, in fn)
    sql_strings: list[tuple[int, str]] = field(default_factory=list)
    long_functions: list[tuple[str, int]] = field(default_factory=list)


def layer_of(module: str) -> tuple[int, str]:
    best = None
    for rank, group, prefixes in LAYERS:
        for p in prefixes:
            if module == p or module.startswith(p + "."):
                if best is None or len(p) > best[2]:
                    best = (rank, group, len(p))
    if best is None:
        return 3, "glue"  # any other top-level module of mocapdb/ is glue
    return best[0], best[1]


def modules(root: Path) -> dict[str, Module]:
    out = {}
    for folder, package in FOLDERS.items():
        base = root / folder
        if not base.is_dir():
            continue
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base).with_suffix("")
            if (
                folder == "mocapdb"
                and rel.parts
                and rel.parts[0] in FOLDERS
                and rel.parts[0] != "mocapdb"
            ):
                continue
            parts = [p for p in rel.parts if p != "__init__"]
            name = ".".join([package, *parts])
            out[name] = _read(name, path)
    return out


def _read(name: str, path: Path) -> Module:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    mod = Module(name, path)
    is_pkg = path.name == "__init__.py"
    base = name if is_pkg else name.rsplit(".", 1)[0]
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            if node.body and isinstance(node.body[0], ast.Expr):
                if isinstance(node.body[0].value, ast.Constant):
                    docstrings.add(id(node.body[0].value))
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            n = (node.end_lineno or node.lineno) - node.lineno + 1
            if n > 60:
                mod.long_functions.append((node.name, n))
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            if id(node) not in docstrings and SQL_TEXT.search(node.value):
                mod.sql_strings.append((node.lineno, node.value[:60]))
    for fn_node, node in _imports(tree):
        in_fn = fn_node is not None
        if isinstance(node, ast.Import):
            for a in node.names:
                mod.imports.append((a.name, node.lineno, in_fn))
        else:
            if node.level:
                pkg = base.split(".")
                pkg = pkg[: len(pkg) - (node.level - 1)]
                target = ".".join(pkg + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                mod.imports.append((f"{target}.{a.name}", node.lineno, in_fn))
    return mod


def _imports(tree):
    """(enclosing function or None, import node) of every import that runs (those under
    ``if TYPE_CHECKING:`` do not)."""

    def visit(node, fn):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            if isinstance(child, ast.Import | ast.ImportFrom):
                yield fn, child
            inner = child if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef) else fn
            yield from visit(child, inner)

    yield from visit(tree, None)


def resolve(target: str, known: dict[str, Module]) -> str | None:
    """The project module an import names (``from a.b import c`` may name a.b or a.b.c)."""
    parts = target.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in known:
            return cand
    return None


@dataclass
class Graph:
    edges: dict[str, set[str]]
    upward: list[tuple[str, str, int]]
    in_function: list[tuple[str, str, int]]
    cycles: list[list[str]]
    sql_strings: list[tuple[str, int, str]]
    long_functions: list[tuple[str, str, int]]


def analyse(root: Path) -> Graph:
    known = modules(root)
    edges: dict[str, set[str]] = {m: set() for m in known}
    upward, in_function = [], []
    for m in known.values():
        for target, line, in_fn in m.imports:
            t = resolve(target, known)
            if t is None or t == m.name:
                continue
            edges[m.name].add(t)
            if in_fn:
                in_function.append((m.name, t, line))
            (src_rank, src_group), (dst_rank, dst_group) = layer_of(m.name), layer_of(t)
            if dst_rank > src_rank or (dst_rank == src_rank and dst_group != src_group):
                upward.append((m.name, t, line))
    return Graph(
        edges,
        upward,
        in_function,
        _cycles(edges),
        [(m.name, line, text) for m in known.values() for line, text in m.sql_strings],
        [(m.name, fn, n) for m in known.values() for fn, n in m.long_functions],
    )


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in sorted(edges):
        if v not in index:
            strong(v)
    return out


if __name__ == "__main__":
    root = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parents[1])
    g = analyse(root)
    n_edges = sum(len(v) for v in g.edges.values())
    print(f"{root}: {len(g.edges)} modules, {n_edges} import edges")
    print(f"upward imports: {len(g.upward)}")
    for e in g.upward:
        print("   ", *e)
    print(f"cycles: {len(g.cycles)}")
    for c in g.cycles:
        print("   ", " <-> ".join(c))
    print(f"imports inside functions: {len(g.in_function)}")
    for e in g.in_function:
        print("   ", *e)
    print(f"inline SQL strings: {len(g.sql_strings)}")
    for e in g.sql_strings:
        print("   ", e[0], e[1], repr(e[2]))
    print(f"functions over 60 lines: {len(g.long_functions)}")
    for e in sorted(g.long_functions, key=lambda x: -x[2]):
        print("   ", *e)
