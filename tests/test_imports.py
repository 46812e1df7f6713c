"""The package's import graph, read from the source (ast): no circle, and no stage imports a later one."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "abts"

#: The stages in data-flow order; a module may import its own stage or an earlier one.
STAGES = ("", "world", "envs", "agent", "control", "evaluate", "training", "results", "policy")
#: Top-level helpers every stage may use.
BASE = {"abts", "abts.atomic", "abts.safe_pt", "abts.xp", "abts.data"}
#: The package's top level holds no more than these modules (besides the stage folders).
TOP_LEVEL = {"__init__.py", "atomic.py", "safe_pt.py", "xp.py", "policy.py"}


def _modules() -> dict[str, Path]:
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found[name] = path
    return found


def _imports(path: Path, name: str, known: set[str]) -> set[str]:
    """Every abts module ``path`` imports, at the top or inside a function (lazy imports count too)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            targets |= {f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names}
    return {t for t in targets if t in known and t != name}


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    known = set(modules)
    return {name: _imports(path, name, known) for name, path in modules.items()}


def _stage(module: str) -> int:
    if module in BASE:
        return 0
    parts = module.split(".")
    return STAGES.index(parts[1]) if len(parts) > 1 and parts[1] in STAGES else 0


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle, as a list of modules, or None (depth-first search with colours)."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_no_import_circle():
    assert _cycle(_graph()) is None, " → ".join(_cycle(_graph()))


def test_the_circle_finder_finds_one():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_stage_imports_a_later_one():
    upward = [
        f"{module} imports {target}"
        for module, targets in _graph().items()
        for target in targets
        if module not in BASE and _stage(target) > _stage(module)
    ]
    assert not upward, upward


def test_the_base_helpers_import_no_stage():
    graph = _graph()
    assert all(target in BASE for module in BASE for target in graph.get(module, ())), {m: graph[m] for m in BASE}


def test_the_agent_imports_nothing_else_of_abts():
    strays = {
        m: t
        for m, t in _graph().items()
        if m.startswith("abts.agent") and t - {"abts"} - {x for x in t if x.startswith("abts.agent")}
    }
    assert not strays, strays


def test_nothing_inside_the_package_imports_the_public_policy_facade():
    assert not [m for m, t in _graph().items() if "abts.policy" in t]


def test_a_handful_of_top_level_modules():
    assert {p.name for p in PACKAGE.glob("*.py")} <= TOP_LEVEL


@pytest.mark.parametrize("name", sorted(_modules()))
def test_every_file_opens_with_a_sentence_on_what_it_holds(name):
    path = _modules()[name]
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
    assert doc and doc.split("\n")[0].rstrip().endswith((".", ":")), f"{path}: no opening sentence"
