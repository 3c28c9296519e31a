"""One format registry: every extension declared once, every consumer reading it,
each format's declared files equal to what it writes, and no output overwriting
another's files."""

import ast
import hashlib
import os
import re
from pathlib import Path

import pytest

from woodgen import Spec
from woodgen.errors import WoodgenError
from woodgen.export import EXTENSIONS, FORMATS, READABLE, check_collisions, output_files
from woodgen_cli.main import main

ROOT = Path(__file__).parent.parent
QUICK = ["--nodes", "2000", "--sections", "3", "--texture-size", "64", "-q"]


def _strings(node) -> list:
    return [e.value for e in getattr(node, "elts", []) + getattr(node, "keys", [])
            if isinstance(e, ast.Constant) and isinstance(e.value, str)]


# the registry and its readers ------------------------------------------------------

def test_each_extension_is_declared_by_one_format():
    written = [ext for f in FORMATS for ext in f.extensions]
    read = written + [ext for f in FORMATS for ext in f.reads]
    assert len(read) == len(set(read)) and all(e == e.lower() and e.startswith(".") for e in read)
    assert list(EXTENSIONS) == written and list(READABLE) == read
    assert {f.key for f in FORMATS} == {"usd", "gltf"} and len({f.key for f in FORMATS}) == len(FORMATS)
    for ext, fmt in READABLE.items():
        assert callable(fmt.files) and fmt.topology(Spec()) in (None, "stable", "varying")


def test_no_module_keeps_its_own_list_of_extensions():
    """A tuple, list, set or dict of two or more extension strings is a second
    list; only the format declarations hold one."""
    exts = set(READABLE)
    declared = {ROOT / "woodgen/export/usd_format.py", ROOT / "woodgen/export/gltf_format.py"}
    found = []
    for path in sorted((ROOT / "woodgen").rglob("*.py")) + sorted((ROOT / "cli").rglob("*.py")):
        if path in declared:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set, ast.Dict)):
                if len([s for s in _strings(node) if s.lower() in exts]) >= 2:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not found, found


def test_farm_validate_render_and_cli_help_read_the_registry(tmp_path, capsys):
    from woodgen.farm import batch
    from woodgen.tools import render, validate

    assert batch.FORMATS == tuple(ext[1:] for ext in EXTENSIONS)
    assert set(render.ASSET_INFO) == {f.key for f in FORMATS}
    for ext, fmt in READABLE.items():  # each format's validator is a function of validate
        mod, _, name = fmt.validator.partition(":")
        assert mod == validate.__name__ and callable(getattr(validate, name))
    (tmp_path / "x.obj").write_text("")
    with pytest.raises(WoodgenError, match=re.escape(", ".join(READABLE))):
        validate.validate_file(tmp_path / "x.obj")
    with pytest.raises(WoodgenError, match=re.escape(" ".join(READABLE))):
        render._asset_info(tmp_path / "x.obj")
    for command, listed in (("generate", " ".join(EXTENSIONS)), ("render", "/".join(READABLE))):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        assert listed in " ".join(capsys.readouterr().out.split())


def test_blender_script_imports_the_kinds_the_registry_names():
    """render_blender.py runs without woodgen: the job names each asset's kind
    (the format's key), and the script knows exactly the registry's kinds."""
    tree = ast.parse((ROOT / "woodgen/data/render_blender.py").read_text())
    kinds = [n.value for n in ast.walk(tree) if isinstance(n, ast.Assign)
             and any(getattr(t, "id", None) == "KINDS" for t in n.targets)]
    assert len(kinds) == 1 and set(_strings(kinds[0])) == {f.key for f in FORMATS}


# declared files = written files ---------------------------------------------------

@pytest.fixture(scope="module", params=["single", "payload"])
def run(request, tmp_path_factory):
    """One small run per layout writing every extension, each into a folder of
    its own, and a.usda with a.usdc into one folder ('both')."""
    from woodgen.pipeline import generate

    d = tmp_path_factory.mktemp(request.param)
    # a short, coarse log (1 year, 32 outline segments instead of the default 5
    # years and 256): which files an output writes does not depend on either
    spec = Spec(nodes=2000, sections=3, years=1.0, segments=32, texture_size=64, layout=request.param)
    alone = [d / ext[1:] / f"a{ext}" for ext in EXTENSIONS]
    both = [d / "both" / "a.usda", d / "both" / "a.usdc"]
    for p in alone + both:
        p.parent.mkdir(exist_ok=True)
    written = [Path(o["path"]) for o in generate(spec, alone + both)["outputs"]]
    return {"spec": spec, "alone": alone, "both": both, "written": written}


def test_declared_files_are_the_files_written(run):
    """What appears in each output's folder is exactly what its format declares."""
    spec = run["spec"]
    for p in run["alone"]:
        declared = output_files(p, spec)
        assert declared[0].path == p and declared[0].role == "asset"
        assert {q.name for q in p.parent.iterdir()} == {f.path.name for f in declared}, p
        assert all(f.path.is_dir() == f.folder for f in declared)
        if p.suffix in (".usdz", ".glb"):
            assert len(declared) == 1
        else:
            assert any(f.role == "payload layer" for f in declared) == (spec.layout == "payload")


def test_write_returns_only_declared_files(run):
    declared = [f for p in run["alone"] + run["both"] for f in output_files(p, run["spec"])]
    for w in run["written"]:
        assert any(w == f.path or (f.folder and f.path in w.parents) for f in declared), w
    assert {f.path for f in declared} <= set(run["written"]) | {w.parent for w in run["written"]}


def _hashes(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in folder.rglob("*") if p.is_file()}


def test_layers_of_one_stem_share_identical_payload_and_textures(run):
    """a.usda and a.usdc share a_textures/ (and a.payload.usdc): both write the
    same bytes there, those a.usdc alone gets; so this is no collision."""
    h_both, h_alone = _hashes(run["both"][0].parent), _hashes(run["alone"][1].parent)
    assert set(h_both) == set(h_alone) | {"a.usda"}
    assert all(h_both[k] == v for k, v in h_alone.items())


def test_render_job_names_the_kind_of_each_asset(run):
    from woodgen.tools import render

    pytest.importorskip("pygltflib")
    for p in run["alone"]:
        assert render._asset_info(p)["kind"] == EXTENSIONS[p.suffix].key


# collisions ----------------------------------------------------------------------

@pytest.fixture
def linked(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to(real, target_is_directory=True)
    (tmp_path / "sub").mkdir()
    return tmp_path


COLLISIONS = [
    (["--layout", "payload", "-o", "x.usdc", "-o", "x.payload.usdc"],
     "outputs x.usdc and x.payload.usdc would both write x.payload.usdc (the payload layer of x.usdc)"),
    (["--layout", "payload", "-o", "x.payload.usdc", "-o", "x.usda"], "the payload layer of x.usda"),
    (["-o", "a.glb", "-o", "sub/../a.glb"], "output sub/../a.glb given twice (as a.glb and sub/../a.glb)"),
    (["-o", "a.glb", "-o", "./a.glb"], "output a.glb given twice"),
    (["-o", "real/a.usdz", "-o", "link/a.usdz"], "given twice (as real/a.usdz and link/a.usdz)"),
    (["-o", "Log.usda", "-o", "log.usda"], "differ only in case"),
    # one stem but for case: the payload layers name different prims
    (["--layout", "payload", "-o", "A.usda", "-o", "a.usdc"],
     "the payload layer of A.usda and the payload layer of a.usdc"),
]


@pytest.mark.parametrize("argv, message", COLLISIONS)
def test_an_output_overwriting_another_is_one_error_line(argv, message, linked, monkeypatch, capsys):
    monkeypatch.chdir(linked)
    before = sorted(p.relative_to(linked) for p in linked.rglob("*"))
    assert main(["generate", *QUICK, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("woodgen: error: ") and message in err[0], err
    assert sorted(p.relative_to(linked) for p in linked.rglob("*")) == before


@pytest.mark.parametrize("outputs, layout", [
    (["a.usda", "a.usdc", "a.usd"], "payload"),  # one stem: shared payload and textures
    (["a.usda", "sub/../a.usdc"], "single"),
    (["a.usdz", "a.usdc", "a.glb"], "payload"),  # a package writes no side file
    (["x.usdc", "x.payload.usdc"], "single"),  # no payload layer in the single layout
    (["a_textures/b.usdc", "a.usdc"], "single"),  # inside a textures folder, no file in common
])
def test_outputs_that_share_nothing_or_identical_files_are_accepted(tmp_path, outputs, layout):
    check_collisions([tmp_path / p for p in outputs], Spec(layout=layout))


def test_check_collisions_resolves_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d").mkdir()
    os.symlink(tmp_path / "d" / "t.glb", tmp_path / "s.glb")  # a link to a file not yet there
    with pytest.raises(WoodgenError, match="given twice"):
        check_collisions([Path("s.glb"), tmp_path / "d" / "t.glb"], Spec())
    with pytest.raises(WoodgenError, match="given twice"):
        check_collisions([Path("x.glb"), tmp_path / "x.glb"], Spec())


def test_farm_asset_names_that_differ_only_in_case_are_refused(tmp_path):
    """Asset folders Log/ and log/ are one folder on case-insensitive file systems."""
    from woodgen.errors import SpecError
    from woodgen.farm.batch import run_batch

    tasks = [{"name": n, "spec": {}, "formats": ["usdc"]} for n in ("Log", "log")]
    with pytest.raises(SpecError, match=r"asset name 'log' given twice \(as 'Log' and 'log'\)"):
        run_batch({"tasks": tasks}, tmp_path / "out")
    tasks = [{"name": "a", "spec": {}, "formats": ["usdc"]}] * 2
    with pytest.raises(SpecError, match="asset name 'a' given twice$"):
        run_batch({"tasks": tasks}, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_farm_formats_of_one_asset_never_collide():
    """A farm writes <name>.<format> for distinct formats into one folder: what
    they write is distinct or shared (one stem), for every layout."""
    from woodgen.farm.batch import FORMATS

    for layout in ("single", "payload"):
        check_collisions([Path(f"asset.{f}") for f in FORMATS], Spec(layout=layout))
