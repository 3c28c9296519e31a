"""The package reads as the pipeline: no stage imports a later stage, and no module
imports one that imports it back (imports inside functions count too)."""

import ast
from pathlib import Path

import woodgen

ROOT = Path(woodgen.__file__).parent
#: The layers, in pipeline order; a module may import its own layer and those before it.
LAYERS = [
    ("base", {"woodgen._version", "woodgen._lazy", "woodgen._numba_cache", "woodgen.errors",
              "woodgen.species", "woodgen.spec", "woodgen.io", "woodgen.ownership", "woodgen.locking",
              "woodgen.schema",
              "woodgen"}),
    ("simulation", {"woodgen.simulation"}),
    ("mesh", {"woodgen.mesh"}),
    ("appearance", {"woodgen.appearance"}),
    ("export", {"woodgen.export"}),
    ("pipeline", {"woodgen.publish", "woodgen.pipeline"}),
    ("farm", {"woodgen.farm"}),
    ("tools", {"woodgen.tools"}),
]


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> int:
    best = None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and (best is None or len(p) > len(best[1])):
                best = (i, p)
    assert best is not None, f"{module} is in no layer: add it to LAYERS"
    return best[0]


def _imports(path: Path) -> set[str]:
    """Every woodgen module ``path`` imports, resolved to absolute names."""
    me = _module(path)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("woodgen")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                src = ".".join(base + ([node.module] if node.module else []))
            else:
                src = node.module or ""
            if not src.startswith("woodgen"):
                continue
            for a in node.names:  # `from pkg import module` imports the module
                sub = f"{src}.{a.name}"
                out.add(sub if (ROOT.parent / (sub.replace(".", "/") + ".py")).exists()
                        or (ROOT.parent / sub.replace(".", "/")).is_dir() else src)
    return out


def _graph() -> dict[str, set[str]]:
    return {_module(p): _imports(p) for p in sorted(ROOT.rglob("*.py")) if "data" not in p.parts}


def test_no_stage_imports_a_later_stage():
    bad = [f"{m} ({LAYERS[_layer(m)][0]}) imports {d} ({LAYERS[_layer(d)][0]})"
           for m, deps in _graph().items() for d in sorted(deps) if _layer(d) > _layer(m)]
    assert not bad, bad


def test_no_import_circles():
    # importing a module runs its package's __init__ first, which only names its
    # submodules lazily: edges from a module to its own parent package do not count
    graph = {m: {d for d in deps if d != m and not m.startswith(d + ".")}
             for m, deps in _graph().items()}
    state, cycles = {}, []

    def visit(m, stack):
        state[m] = 1
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d, stack + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, cycles
