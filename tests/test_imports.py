"""The package's import graph: no cycle, and no import from a lower pipeline stage up to a higher one.

The graph is read from the source with :mod:`ast` (top-level and function-local
imports alike, since a lazy import is a dependency too); nothing is imported.
Stages, lowest first: the building blocks (the skills' rules and task checks,
character, motion, world, sim, the low-level video of render) < tracking <
feedback < parameterize < plan and playback; the command modules (those
``cli.COMMANDS`` names, the ``cli`` and the ``evaluate`` dispatcher) sit on top:
they may import any stage, while a stage's library modules import only their
own stage and those below.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "terrain_runner"

#: module prefix -> stage rank (the longest matching prefix wins)
RANKS = {
    "terrain_runner": 0,  # __init__, errors
    "terrain_runner.skills": 1,  # each skill's rules: plain data every stage reads
    "terrain_runner.tasks": 1,  # each clearing skill's task checks, on plain arrays
    "terrain_runner.character": 1,
    "terrain_runner.motion": 1,
    "terrain_runner.world": 1,
    "terrain_runner.sim": 1,
    "terrain_runner.render": 1,  # the low-level video
    "terrain_runner.tracking": 2,
    "terrain_runner.feedback": 3,
    "terrain_runner.parameterize": 4,
    "terrain_runner.plan": 5,
    "terrain_runner.render.playback": 5,  # plays every stage's result
    "terrain_runner.compose": 6,  # composition and the online runner: every stage below
    "terrain_runner.loader": 6,  # a skill assembled from every stage, its composition too
    "terrain_runner.parallel": 1,  # runs named tasks; imports no stage
    "terrain_runner.workers": 7,  # the lower stages' tasks, rebuilt with the loader
    "terrain_runner.cli": 7,
    "terrain_runner.evaluate": 7,
}
TOP = max(RANKS.values())


def package_modules(src: Path, package: str) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under ``src/package``."""
    mods = {}
    for f in sorted((src / package).rglob("*.py")):
        name = ".".join(f.relative_to(src).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = f
    return mods


def import_graph(src: Path, package: str) -> dict[str, set[str]]:
    """Module -> the package's modules it imports (anywhere in its body).

    ``from a.b import c`` counts ``a.b`` and, where it is a module, ``a.b.c``;
    relative imports are resolved; a module's import of its own parent package
    (which Python runs first anyway) is left out.
    """
    mods = package_modules(src, package)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        base = m if f.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = base.split(".")
                    parts = parts[: len(parts) - node.level + 1]
                    mod = ".".join(parts + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
            else:
                continue
            for t in targets:
                parent = m.startswith(t + ".") and mods.get(t, Path()).name == "__init__.py"
                if t in mods and t != m and not parent:
                    graph[m].add(t)
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(cycles)


def rank_of(module: str, ranks: dict[str, int]) -> int | None:
    """The rank of the longest prefix of ``module`` in ``ranks``, or None."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        prefix = ".".join(parts[:n])
        if prefix in ranks:
            return ranks[prefix]
    return None


def upward_imports(
    graph: dict[str, set[str]], ranks: dict[str, int], commands: set[str] = frozenset()
) -> list[tuple[str, str]]:
    """``(importer, imported)`` where the imported module's stage is above the importer's.

    A command module imports as if it were on top; as an import, it has its stage's rank.
    """
    top = max(ranks.values())
    out = []
    for m, targets in sorted(graph.items()):
        mine = top if m in commands else rank_of(m, ranks)
        for t in sorted(targets):
            if rank_of(t, ranks) > mine:
                out.append((m, t))
    return out


def command_modules() -> set[str]:
    """The modules that ``cli.COMMANDS`` names, read from ``cli.py``'s source."""
    tree = ast.parse((SRC / PACKAGE / "cli.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", "") == "COMMANDS":
            return {module for module, _ in ast.literal_eval(node.value).values()}
    raise AssertionError("cli.py has no COMMANDS")


# --- the package -------------------------------------------------------------


def test_the_package_has_no_import_cycle():
    cycles = find_cycles(import_graph(SRC, PACKAGE))
    assert not cycles, "import cycles:\n" + "\n".join(" ".join(c) for c in cycles)


def test_every_module_has_a_stage():
    missing = [m for m in package_modules(SRC, PACKAGE) if rank_of(m, RANKS) is None]
    assert not missing, f"give these modules a stage in RANKS: {missing}"


def test_no_stage_imports_a_higher_stage():
    commands = command_modules()
    assert "terrain_runner.evaluate" in commands
    up = upward_imports(import_graph(SRC, PACKAGE), RANKS, commands)
    assert not up, "imports up the pipeline:\n" + "\n".join(f"{a} -> {b}" for a, b in up)


# --- the checker itself, on a tiny package -----------------------------------


@pytest.fixture
def tiny(tmp_path):
    """``pkg``: ``low.a`` imports ``high.b`` lazily and ``high.b`` imports ``low.a`` (a cycle)."""
    for d in ("pkg", "pkg/low", "pkg/high"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "__init__.py").write_text("")
    (tmp_path / "pkg/low/a.py").write_text("def f():\n    from pkg.high import b\n")
    (tmp_path / "pkg/high/b.py").write_text("from ..low.a import f\nimport pkg.low.c\n")
    (tmp_path / "pkg/low/c.py").write_text("from . import a\n")
    return tmp_path


def test_checker_finds_a_cycle_through_a_lazy_and_a_relative_import(tiny):
    graph = import_graph(tiny, "pkg")
    assert graph["pkg.low.a"] == {"pkg.high", "pkg.high.b"}
    assert graph["pkg.high.b"] == {"pkg.low.a", "pkg.low.c"}
    assert graph["pkg.low.c"] == {"pkg.low.a"}
    assert find_cycles(graph) == [["pkg.high.b", "pkg.low.a", "pkg.low.c"]]
    (tiny / "pkg/low/a.py").write_text("def f():\n    pass\n")
    assert find_cycles(import_graph(tiny, "pkg")) == []


def test_checker_finds_an_upward_import_and_lets_commands_import_anything(tiny):
    graph = import_graph(tiny, "pkg")
    ranks = {"pkg": 0, "pkg.low": 1, "pkg.high": 2}
    assert upward_imports(graph, ranks) == [("pkg.low.a", "pkg.high"), ("pkg.low.a", "pkg.high.b")]
    assert upward_imports(graph, ranks, commands={"pkg.low.a"}) == []
