"""The import structure both packages promise (docs/develop.md, "Layers").

* ``mavquad`` never imports ``sitl_bridge``, pymavlink or mcap: the design core stays pure.
* ``sitl_bridge`` is built in layers: an import points to a lower layer or stays inside its
  own package, never up and never sideways into another package of the same layer.
* No circle: no module imports itself through others, lazily (inside a function) or for
  typing only (``if TYPE_CHECKING``) included, in either package.
* No private name (``_x``) is imported from another package. ``sitl_bridge.fly`` and
  ``sitl_bridge.procs`` are each in the package ``sitl_bridge``; ``sitl_bridge.link.client`` is in
  ``sitl_bridge.link``. Tests may use private names; this file checks the packages only.

Every import statement counts, wherever it sits, because a lazy import is still a
dependency: it only moves the cost, not the direction.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FORBIDDEN_IN_CORE = ("sitl_bridge", "pymavlink", "mcap")

#: sitl_bridge's units, bottom to top (docs/develop.md holds the same table). A unit is a
#: subpackage or a top-level module; units on one line share a layer and may not import
#: each other.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "version"),
    ("procs",),
    ("link",),
    ("params",),
    ("sim", "record"),
    ("fly",),
    ("check",),
    ("logs",),
    ("stacks",),
    ("campaign",),
    ("demo",),
    ("api",),
    ("cli",),
    ("",),  # sitl_bridge/__init__.py: the public API, imported by nothing inside
)
LAYER_OF = {unit: i for i, units in enumerate(LAYERS) for unit in units}


@dataclass(frozen=True)
class Edge:
    """One import: ``src`` module takes ``name`` (None: the module itself) from ``dst``."""

    src: str
    dst: str
    name: str | None
    where: str


def _modules(pkg: str) -> dict[str, Path]:
    mods = {}
    for path in sorted((REPO / pkg).rglob("*.py")):
        parts = list(path.relative_to(REPO).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


MODULES = {**_modules("mavquad"), **_modules("sitl_bridge")}


def _resolve(mod: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = mod.split(".")
    if MODULES[mod].name != "__init__.py":
        base = base[:-1]
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _edges() -> list[Edge]:
    edges = []
    for mod, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            where = f"{path.relative_to(REPO)}:{getattr(node, 'lineno', 0)}"
            if isinstance(node, ast.Import):
                edges += [Edge(mod, a.name, None, where) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                dst = _resolve(mod, node)
                for a in node.names:
                    sub = f"{dst}.{a.name}"
                    edges.append(Edge(mod, sub, None, where) if sub in MODULES
                                 else Edge(mod, dst, a.name, where))
    return edges


EDGES = _edges()
INTERNAL = [e for e in EDGES if e.dst in MODULES and e.src != e.dst]


def _package(mod: str) -> str:
    return mod if MODULES[mod].name == "__init__.py" else mod.rpartition(".")[0]


def _unit(mod: str) -> str:
    """sitl_bridge's unit of a module: its first component below sitl_bridge ('' = root)."""
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_core_imports_nothing_of_the_bridge() -> None:
    offenders = [f"{e.where}: {e.dst}" for e in EDGES
                 if e.src.startswith("mavquad") and e.dst.split(".")[0] in FORBIDDEN_IN_CORE]
    assert not offenders, offenders


def test_every_bridge_unit_has_a_layer() -> None:
    units = {_unit(m) for m in MODULES if m.split(".")[0] == "sitl_bridge"}
    assert units == set(LAYER_OF), f"add to LAYERS or remove: {units ^ set(LAYER_OF)}"


def test_bridge_imports_point_down() -> None:
    offenders = []
    for e in INTERNAL:
        if not (e.src.startswith("sitl_bridge") and e.dst.startswith("sitl_bridge")):
            continue
        src, dst = _unit(e.src), _unit(e.dst)
        if src != dst and LAYER_OF[dst] >= LAYER_OF[src]:
            offenders.append(f"{e.where}: {e.src} (layer {LAYER_OF[src]}) imports {e.dst} "
                             f"(layer {LAYER_OF[dst]})")
    assert not offenders, "\n".join(offenders)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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


def test_no_circles() -> None:
    graph: dict[str, set[str]] = {}
    for e in INTERNAL:
        # a package's __init__ importing its own submodules is how a package shows its
        # parts; a submodule importing its package's __init__ back would close a circle
        graph.setdefault(e.src, set()).add(e.dst)
    assert _cycles(graph) == []


def test_no_private_name_crosses_a_package() -> None:
    offenders = [f"{e.where}: {e.src} takes {e.name} from {e.dst}" for e in INTERNAL
                 if e.name is not None and e.name.startswith("_")
                 and not (e.name.startswith("__") and e.name.endswith("__"))
                 and _package(e.src) != _package(e.dst)]
    assert not offenders, "\n".join(offenders)


@pytest.mark.parametrize("rule", [test_bridge_imports_point_down, test_no_circles,
                                  test_no_private_name_crosses_a_package])
def test_the_rules_catch_a_breach(rule: object) -> None:
    """Each rule fails on an import that breaks it (so a rule that checks nothing fails)."""
    breach = {
        test_bridge_imports_point_down: Edge("sitl_bridge.link.client", "sitl_bridge.fly",
                                             "fly", "made up"),
        test_no_circles: Edge("sitl_bridge.errors", "sitl_bridge.fly", None, "made up"),
        test_no_private_name_crosses_a_package: Edge("sitl_bridge.fly",
                                                     "sitl_bridge.link.client", "_private",
                                                     "made up"),
    }[rule]  # type: ignore[index]
    globals_ = globals()
    saved = globals_["INTERNAL"]
    globals_["INTERNAL"] = [*saved, breach]
    try:
        with pytest.raises(AssertionError):
            rule()  # type: ignore[operator]
    finally:
        globals_["INTERNAL"] = saved
