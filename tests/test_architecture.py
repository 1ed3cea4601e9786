"""The package's layering, read from its own imports (stdlib ast): no circle, nothing upward.

Every top-level module and subpackage of gradientd/ is a node; each node sits in one layer
of LAYERS (the table docs/architecture.md shows) and may import only nodes of the layers
below it. An import is any `import` / `from ... import` (at module level or inside a
function, absolute or relative) and `importlib.import_module("literal")`. The estimation
registry's "module:attr" strings (gradientd.model.params.METHODS) are resolved at first
use, not imported; they must name a module and attribute that exist.
"""

from __future__ import annotations

import ast
import importlib
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "gradientd"
DOC = REPO / "docs" / "architecture.md"

# (layer, nodes, what they are). A node imports only nodes of lower layers.
LAYERS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("base", ("gradientd", "samples", "files", "bundled"),
     "shared types (Signal, Sample, Estimate, Status), safe file opening, bundled data"),
    ("validation", ("validate",),
     "YAML loading and `Section`: one-line errors naming file, line and key"),
    ("models", ("model", "sim", "settings"),
     "the car (params, flat-road model, driveline); the simulated car; the service's settings"),
    ("core", ("can", "estimation"),
     "frames <-> samples (DBC, codec, logs, socket); the pure estimator"),
    ("assembly", ("config", "replay", "evaluation"),
     "one config from every section; the offline pipeline; scores on simulated drives"),
    ("commissioning", ("commissioning",),
     "a config's mapping checked against a recording of the car, and corrected"),
    ("applications", ("calibration", "service", "fleet"),
     "calibration from recorded drives; the daemon; batch replay and road maps"),
    ("commands", ("commands",),
     "the CLI: parse arguments, call one function, map errors to exit codes"),
    ("entry", ("__main__",), "`python -m gradientd`"),
)  # fmt: skip

# What a node must never import, even where the layers would allow it.
FORBIDDEN = {
    "estimation": {"calibration", "service", "commands", "fleet"},
    # the simulator is the ground truth: nothing of the estimator side, nothing at all
    "sim": {node for _, nodes, _ in LAYERS for node in nodes} - {"sim"},
}
ARGPARSE_ONLY_IN = "commands"

LAYER_OF = {node: i for i, (_, nodes, _) in enumerate(LAYERS) for node in nodes}


def _modules(package: Path = PACKAGE) -> dict[str, Path]:
    """Dotted module name -> file, for every .py of the package."""
    out = {}
    for f in sorted(package.rglob("*.py")):
        parts = f.relative_to(package.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _imported(tree: ast.AST, module: str, is_pkg: bool) -> Iterator[tuple[str, str | None]]:
    """(module, name) for every import: `import a.b` gives (a.b, None), `from a import b`
    gives (a, b), `importlib.import_module("a.b")` gives (a.b, None)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from ((a.name, None) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the module's own package up
                parts = module.split(".")
                up = parts[: len(parts) - node.level + (1 if is_pkg else 0)]
                base = ".".join([*up, base] if base else up)
            yield from ((base, a.name) for a in node.names)
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            yield node.args[0].value, None


def module_graph(package: Path = PACKAGE) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(module -> package modules it imports, module -> other top-level names it imports).

    `from pkg import name` is an import of pkg/name.py where that file exists, else of
    pkg/__init__.py (as /work/shared/tools/import-circles.py counts them)."""
    mods = _modules(package)
    edges: dict[str, set[str]] = {m: set() for m in mods}
    outside: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        tree = ast.parse(f.read_text(), str(f))
        for base, name in _imported(tree, m, f.name == "__init__.py"):
            if base.split(".")[0] != package.name:
                outside[m].add(base.split(".")[0])
                continue
            target = f"{base}.{name}" if name and f"{base}.{name}" in mods else base
            while target and target not in mods:
                target = target.rpartition(".")[0]
            if target and target != m:
                edges[m].add(target)
    return edges, outside


def node_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def node_graph(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for m, targets in edges.items():
        a = node_of(m)
        out.setdefault(a, set())
        out[a].update(b for b in map(node_of, targets) if b != a)
    return out


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one member (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges.get(root, ()))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


EDGES, OUTSIDE = module_graph()
NODES = node_graph(EDGES)


def test_the_graph_is_read():
    """The walk sees the package as it is (a broken walk would pass every other test)."""
    assert len(EDGES) > 80
    assert "gradientd.estimation.frontend" in EDGES["gradientd.estimation.fusion"]
    assert {"config", "can", "estimation"} <= NODES["service"]


def test_every_node_has_one_layer():
    listed = [node for _, nodes, _ in LAYERS for node in nodes]
    assert len(listed) == len(set(listed)), "a node is in two layers"
    assert set(NODES) == set(listed), (
        f"not in LAYERS: {sorted(set(NODES) - set(listed))}; "
        f"in LAYERS but not in the package: {sorted(set(listed) - set(NODES))}"
    )


def test_no_module_level_circle():
    found = circles(EDGES)
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


def test_no_node_level_circle():
    found = circles(NODES)
    assert not found, "node circles: " + "; ".join(" <-> ".join(c) for c in found)


def test_imports_go_down_the_layers_only():
    bad = [
        f"{m} -> {t} ({LAYERS[LAYER_OF[node_of(m)]][0]} -> {LAYERS[LAYER_OF[node_of(t)]][0]})"
        for m, targets in sorted(EDGES.items())
        for t in sorted(targets)
        if node_of(t) != node_of(m) and LAYER_OF[node_of(t)] >= LAYER_OF[node_of(m)]
    ]
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_forbidden_imports():
    bad = [
        f"{m} -> {t}"
        for m, targets in sorted(EDGES.items())
        for t in sorted(targets)
        if node_of(t) in FORBIDDEN.get(node_of(m), ())
    ]
    assert not bad, "forbidden imports:\n" + "\n".join(bad)


def test_argparse_only_in_commands():
    bad = sorted(
        m for m, tops in OUTSIDE.items() if "argparse" in tops and node_of(m) != ARGPARSE_ONLY_IN
    )
    assert not bad, f"argparse outside gradientd/{ARGPARSE_ONLY_IN}/: {bad}"


def _late_bound() -> list[tuple[str, str]]:
    """("module:attr", where) for every such string constant in the package."""
    pattern = re.compile(rf"^{PACKAGE.name}(\.\w+)+:\w+$")
    out = []
    for m, f in _modules().items():
        for node in ast.walk(ast.parse(f.read_text())):
            if (
                isinstance(node, ast.Constant)
                and isinstance(node.value, str)
                and pattern.match(node.value)
            ):
                out.append((node.value, m))
    return out


@pytest.mark.parametrize("path, where", _late_bound())
def test_late_bound_module_attr_strings_resolve(path: str, where: str):
    module, _, attr = path.partition(":")
    assert hasattr(importlib.import_module(module), attr), f"{where}: {path} does not resolve"


def layer_table() -> list[str]:
    """The LAYERS table as docs/architecture.md shows it (markdown rows)."""
    rows = ["| layer | nodes | what |", "|---|---|---|"]
    for i, (name, nodes, what) in reversed(list(enumerate(LAYERS))):
        rows.append(f"| {i} {name} | {', '.join(f'`{n}`' for n in nodes)} | {what} |")
    return rows


def test_the_architecture_doc_shows_this_table():
    text = DOC.read_text()
    missing = [row for row in layer_table() if row not in text.splitlines()]
    assert not missing, (
        "docs/architecture.md does not show the layer table of tests/test_architecture.py; "
        "its rows are:\n" + "\n".join(layer_table())
    )
