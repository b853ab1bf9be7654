"""The house: imports go one way (no circles), and each folder of ``bench/`` imports only from the ones below it.

The import graph is read from the source with :mod:`ast` (every ``import``,
at module level or inside a function, since a lazy import is still a
dependency), over the package ``bench`` and its two subpackages whose folders sit at the root,
``bench.controllers`` (``controllers/``) and ``bench.plants`` (``plants/``: shipped inside ``bench`` through
the symlinks ``bench/controllers`` and ``bench/plants``, so an install adds no generic top-level name).
``docs/architecture.md`` describes the layers.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: (folder at the root, its module name)
PACKAGES = (("bench", "bench"), ("controllers", "bench.controllers"), ("plants", "bench.plants"))

#: bench's rooms from the bottom of the stack up; a module may import only from its own room and the ones before
#: it. The plugin author's interface (errors, registry, control) and the plants are the base; the project's own
#: controllers are plugins like any other: bench finds them through the registry and never imports them.
LAYERS = (
    ("base", ("bench.errors", "bench.registry", "bench.control", "bench.plants")),
    ("scenarios", ("bench.scenarios",)),
    ("controllers", ("bench.controllers",)),
    ("analysis", ("bench.analysis",)),
    ("sim", ("bench.sim",)),
    ("logs", ("bench.logs", "bench.datasets")),
    ("report", ("bench.report",)),
    ("studies", ("bench.studies",)),
    ("interface", ("bench.cli", "bench.api", "bench.gym", "bench")),
)


def _modules() -> dict[str, Path]:
    out = {}
    for folder, name in PACKAGES:  # rglob does not follow the symlinks bench/controllers, bench/plants
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = name.split(".") + list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module ``name`` refers to (the longest known prefix), or None for a third-party one."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in MODULES:
            return candidate
        parts.pop()
    return None


def imports_of(module: str) -> set[str]:
    """Every project module ``module`` imports (module level and inside functions)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if (target := _resolve(alias.name)) is not None:
                    out.add(target)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's package
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            for alias in node.names:  # `from bench import registry` names a submodule
                target = _resolve(f"{prefix}.{alias.name}") if f"{prefix}.{alias.name}" in MODULES else _resolve(prefix)
                if target is not None:
                    out.add(target)
    out.discard(module)
    return out


GRAPH = {m: imports_of(m) for m in MODULES}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_lazy_and_relative_imports():
    # the walker itself: a known module-level, a known lazy (function-level) and a `from bench import x` import
    assert "bench.sim.engine" in GRAPH["bench.sim.harness"]
    assert "bench.report.build" in GRAPH["bench.studies.matrix"]  # imported inside run_command
    assert "bench.registry" in GRAPH["bench.cli.list"]  # `from bench import registry`
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circles():
    cycles = _cycles(GRAPH)
    assert cycles == [], "import circles: " + "; ".join(" <-> ".join(c) for c in cycles)


def _layer(module: str) -> int:
    best, rank = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, rank = len(p), i
    assert rank is not None, f"{module} belongs to no layer of LAYERS"
    return rank


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_go_down_the_stack(module):
    mine = _layer(module)
    above = sorted(t for t in GRAPH[module] if _layer(t) > mine)
    assert not above, f"{module} ({LAYERS[mine][0]}) imports from rooms above it: " + ", ".join(
        f"{t} ({LAYERS[_layer(t)][0]})" for t in above)


def test_bench_top_level_is_small():
    top = sorted(p.name for p in (ROOT / "bench").glob("*.py"))
    assert len(top) <= 6, top
    rooms = sorted(p.name for p in (ROOT / "bench").iterdir() if (p / "__init__.py").is_file())
    assert rooms == ["analysis", "cli", "controllers", "gym", "logs", "plants", "report", "scenarios", "sim", "studies"]
    # controllers/ and plants/ sit at the root and are bench's subpackages through symlinks (docs/robustness.md)
    assert all((ROOT / "bench" / d).is_symlink() and (ROOT / "bench" / d).resolve() == ROOT / d
               for d in ("controllers", "plants"))


def test_no_module_imports_the_folders_as_top_level_packages():
    # an install ships controllers/ and plants/ only as bench.controllers and bench.plants: `import controllers`
    # works in a checkout (the root is on sys.path) but not from a wheel, and would load a second copy of a law
    bare = []
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module] if isinstance(node, ast.ImportFrom) and not node.level and node.module else [])
            bare += [f"{module}: {n}" for n in names if n.split(".")[0] in ("controllers", "plants")]
    assert bare == []


#: A module a reader takes in at one sitting: the house splits one that grows past ~600 lines along its seams.
MAX_MODULE_LINES = 650
#: Modules allowed over the limit for now, module -> its length when listed, each with a comment saying who splits
#: it; the lead removes an entry once its module is split. Never a silent skip: an entry whose module is under the
#: limit again, or grew past its listed length, fails. Empty: bench/studies/matrix.py (808 lines when this test was
#: written) was split by helper D before it landed.
OVERSIZED: dict[str, int] = {}


def _lines(path: Path) -> int:
    return len(path.read_text().splitlines())


def test_no_module_exceeds_the_line_limit():
    too_long = sorted((_lines(path), module) for module, path in MODULES.items()
                      if _lines(path) > MAX_MODULE_LINES and module not in OVERSIZED)
    assert not too_long, f"modules over {MAX_MODULE_LINES} lines (split along their seams): " + ", ".join(
        f"{m} ({MODULES[m].relative_to(ROOT)}: {n} lines)" for n, m in too_long)


def test_the_oversized_allow_list_is_current():
    stale = [f"{m}: {_lines(MODULES[m])} lines, under the limit again: remove it from OVERSIZED" for m in OVERSIZED
             if m in MODULES and _lines(MODULES[m]) <= MAX_MODULE_LINES]
    grown = [f"{m}: grew to {_lines(MODULES[m])} lines (listed at {n}): split it" for m, n in OVERSIZED.items()
             if m in MODULES and _lines(MODULES[m]) > n]
    gone = [f"{m}: no such module" for m in OVERSIZED if m not in MODULES]
    assert not (stale + grown + gone), "; ".join(stale + grown + gone)
