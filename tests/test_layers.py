"""The import graph is the pipeline: layers in order, no upward imports, no cycles.

Every ``import`` / ``from ... import`` of ``synth`` and ``modelgen`` (module level or
inside a function) is an edge; a module may import its own layer or lower ones.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: synth's layers, lowest first: a module imports only from its layer or lower ones.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("synth.errors", "synth.spectra", "synth.persistence", "synth.threads"),
    ("synth.control",),
    ("synth.cycle",),
    ("synth.sim",),
    ("synth.gaits",),
    ("synth.analysis",),
    ("synth.synthesis",),
    ("synth.design",),
    ("synth.experiments",),
    ("synth.cli",),
)
#: The BMI engine knows nothing about robots: it imports only the bottom layer.
ENGINE = "synth.synthesis"


def _modules() -> dict[str, Path]:
    out = {}
    for package in ("synth", "modelgen"):
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def _edges(modules: dict[str, Path]) -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    origin = ".".join(base + ([node.module] if node.module else []))
                else:
                    origin = node.module or ""
                for alias in node.names:
                    full = f"{origin}.{alias.name}"
                    targets.add(full if full in modules else origin)
            elif isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
        edges[name] = {t for t in targets if t in modules and t != name}
    return edges


def _layer(name: str) -> int | None:
    for index, prefixes in enumerate(LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return index
    return None


def test_every_synth_module_has_a_layer() -> None:
    missing = [m for m in _modules() if m.startswith("synth.") and _layer(m) is None]
    assert not missing, f"modules outside every layer of LAYERS: {missing}"


def test_no_upward_imports() -> None:
    modules = _modules()
    bad = []
    for source, targets in _edges(modules).items():
        if source.startswith("modelgen"):
            bad += [(source, t) for t in targets if t.startswith("synth")]
            continue
        low = _layer(source)
        if low is None:  # the package __init__: re-exports (lazily) from every layer
            continue
        for target in targets:
            high = _layer(target)
            if high is not None and high > low:
                bad.append((source, target))
            if source.startswith(ENGINE) and high not in (0, low):
                bad.append((source, target))
    assert not bad, "upward imports (source -> target): " + ", ".join(f"{s} -> {t}" for s, t in bad)


def test_no_import_cycles() -> None:
    edges = _edges(_modules())
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if nxt == "synth":  # the lazy re-export package is no dependency
                continue
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)
