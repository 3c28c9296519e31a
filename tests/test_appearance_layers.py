"""The appearance stage's modules import in one direction: params at the bottom,
then the kernels, the colour model, the baker and the stage on top. Read from
the sources (every import, also those inside functions), so a late import cannot
hide a circle."""

import ast
import pathlib

import woodgen.appearance

PACKAGE = "woodgen.appearance"
ROOT = pathlib.Path(woodgen.appearance.__file__).parent
#: What the numba kernels may import of woodgen.
KERNEL_IMPORTS = {"woodgen.appearance.params", "woodgen.mesh.labels", "woodgen.appearance._colour_kernels"}


def _is_module(name: str) -> bool:
    return (ROOT.parents[1] / name.replace(".", "/")).with_suffix(".py").exists()


def _imports(path: pathlib.Path) -> set:
    """The woodgen modules a source file of the package imports, anywhere in it."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            parent = PACKAGE.split(".")[:len(PACKAGE.split(".")) - node.level + 1]
            mod = ".".join(parent + [node.module] if node.module else parent) if node.level else node.module
            subs = {f"{mod}.{a.name}" for a in node.names if _is_module(f"{mod}.{a.name}")}
            out |= subs or {mod}  # "from . import colour" imports the module colour
    return {m for m in out if m.startswith("woodgen")}


def _graph() -> dict:
    return {f"{PACKAGE}.{p.stem}": _imports(p) for p in sorted(ROOT.glob("*.py")) if p.stem != "__init__"}


def test_no_module_imports_one_that_imports_it_back():
    graph = _graph()
    assert len(graph) >= 6 and graph[f"{PACKAGE}.stage"] >= {f"{PACKAGE}.colour", f"{PACKAGE}.textures"}

    def reach(start):
        seen, todo = set(), [start]
        while todo:
            for nxt in graph.get(todo.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen

    circles = sorted(m for m in graph if m in reach(m))
    assert not circles, circles


def test_kernels_import_only_the_parameters_and_the_labels():
    graph = _graph()
    for name in (f"{PACKAGE}._colour_kernels", f"{PACKAGE}._texture_kernels"):
        assert graph[name] <= KERNEL_IMPORTS, (name, graph[name] - KERNEL_IMPORTS)
    assert graph[f"{PACKAGE}.params"] == set()  # the bottom
