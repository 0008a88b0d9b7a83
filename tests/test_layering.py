"""The package's layering, read from the source with `ast`: no import cycle between jaxnav's top-level
packages (counting imports inside functions too: a late import hides a cycle, it does not remove it),
and no function too long to read."""

from __future__ import annotations

import ast
import itertools
import pathlib

import jaxnav

ROOT = pathlib.Path(jaxnav.__file__).parent
# The CLI's argument table is one long declaration, read as a table, not as logic.
LONG_FUNCTION_EXEMPT = {("cli.py", "build_parser")}
MAX_FUNCTION_LINES = 80
# jaxnav modules a function may import late, and why: the optional extras (imported where they run, so
# a missing extra is an error naming it), and one cycle a family's kind closes. cli.py imports each
# subcommand's modules when it runs, for the same reason.
LATE_IMPORTS = {
    "jaxnav.client": "the serve extra (websockets, msgpack)",
    "jaxnav.serve": "the serve extra",
    "jaxnav.serve.server": "the serve extra",
    "jaxnav.encoders.pretrain_heads": "builds on vilt.py, whose ModelKind names it",
}


def _unit(path: pathlib.Path) -> str:
    """The top-level package (or module) a file belongs to: 'train' for jaxnav/train/loop.py."""
    return path.relative_to(ROOT).with_suffix("").parts[0]


def package_imports() -> dict[str, dict[str, str]]:
    """{unit: {imported unit: the first file and line that imports it}} over every import statement."""
    graph: dict[str, dict[str, str]] = {}
    for path in sorted(ROOT.rglob("*.py")):
        unit = _unit(path)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
                if node.module == "jaxnav":  # `from jaxnav import __version__`, or a subpackage
                    names = [f"jaxnav.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                parts = name.split(".")
                if parts[0] != "jaxnav" or len(parts) < 2 or not (ROOT / parts[1]).exists() and not (
                    ROOT / f"{parts[1]}.py"
                ).exists():
                    continue
                if parts[1] != unit:
                    where = f"{path.relative_to(ROOT.parent)}:{node.lineno}"
                    graph.setdefault(unit, {}).setdefault(parts[1], where)
    return graph


def find_cycle(graph: dict[str, dict[str, str]]) -> list[str] | None:
    """One cycle of the graph as [a, b, ..., a], or None (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: finished
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, {})):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_find_cycle_finds_one_and_only_one():
    assert find_cycle({"a": {"b": ""}, "b": {"c": ""}, "c": {"a": ""}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b": ""}, "b": {"c": ""}, "c": {}}) is None


def test_no_import_cycle_between_packages():
    graph = package_imports()
    assert "train" in graph and "policy" in graph["train"]  # the walk sees real imports
    cycle = find_cycle(graph)
    if cycle:
        steps = [f"{a} -> {b} ({graph[a][b]})" for a, b in itertools.pairwise(cycle)]
        raise AssertionError("import cycle: " + "; ".join(steps))


def test_no_function_over_80_lines():
    long = []
    for path in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES and (str(path.relative_to(ROOT)), node.name) not in LONG_FUNCTION_EXEMPT:
                    long.append(f"{path.relative_to(ROOT.parent)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, "functions over 80 lines: " + ", ".join(long)


def test_jaxnav_imports_are_at_the_top_but_the_extras():
    late = []
    for path in sorted(ROOT.rglob("*.py")):
        if path.name == "cli.py":
            continue
        tree = ast.parse(path.read_text(), str(path))
        top = set(map(id, tree.body))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("jaxnav"):
                if id(node) not in top and node.module not in LATE_IMPORTS:
                    inside_if = any(node in getattr(n, "body", []) for n in tree.body if isinstance(n, ast.If))
                    if not inside_if:
                        late.append(f"{path.relative_to(ROOT.parent)}:{node.lineno} {node.module}")
    assert not late, "late imports of jaxnav modules: " + ", ".join(late)
