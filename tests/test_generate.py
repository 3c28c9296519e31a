"""`woodgen generate`: defaults, presets + flag overrides, several outputs, --json."""

import hashlib
import json
from pathlib import Path

import pytest

from woodgen import Spec, load_preset
from woodgen.tools.validate import validate_file
from woodgen_cli.main import main

SAMPLES = sorted(p for p in (Path(__file__).parent.parent / "samples").glob("*.toml")
                 if p.name != "farm.toml")
QUICK = ["--nodes", "2000", "--sections", "3", "--segments", "48", "--texture-size", "256"]
#: Each preset runs the whole chain to a valid asset; whether the preset's spec
#: reaches the asset does not depend on the texture size, the outline's
#: segments or the number of Sections meshed (the preset's years, species,
#: diameter and physics stay its own).
PRESET_QUICK = ["--nodes", "2000", "--sections", "2", "--segments", "32", "--texture-size", "64"]


@pytest.mark.slow
def test_default_writes_aged_log(tmp_path, monkeypatch, capsys):
    """The README's main command: no arguments, a real aged log asset."""
    monkeypatch.chdir(tmp_path)
    assert main([]) == 0
    out = tmp_path / "aged_log.usd"
    assert out.exists() and out.stat().st_size > 100_000
    assert validate_file(out) == []
    from pxr import Usd

    stage = Usd.Stage.Open(str(out))
    # Spec().sections Sections, 12 frames each at 24 fps
    assert stage.GetEndTimeCode() - stage.GetStartTimeCode() == 24 * 12
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == 24
    assert sorted(p.name for p in tmp_path.iterdir()) == ["aged_log.usd", "aged_log_textures"]
    tex = sorted(p.name for p in (tmp_path / "aged_log_textures").iterdir())
    # one Section atlas for each of the three maps, nothing else
    assert tex == ["atlas_base_color.png", "atlas_normal.png", "atlas_roughness.png"]


@pytest.mark.slow
@pytest.mark.parametrize("preset", SAMPLES, ids=lambda p: p.stem)
def test_presets_run(preset, tmp_path, capsys):
    out = tmp_path / "log.usdc"
    assert main(["generate", str(preset), *PRESET_QUICK, "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    spec = load_preset(preset)
    assert summary["spec"]["species"] == spec.species
    assert summary["spec"]["diameter"] == spec.diameter
    assert summary["spec"]["nodes"] == 2000  # flag beats preset
    assert validate_file(out) == []


@pytest.fixture(scope="module")
def flags_run(tmp_path_factory):
    """One run for the flag-override and --gltf-mode tests: a preset, flags that
    override it, three outputs (USD text, GLB in morph mode, USDZ) and --json."""
    import contextlib
    import io

    folder = tmp_path_factory.mktemp("flags")
    preset = Path(__file__).parent.parent / "samples" / "hinoki_5y.toml"
    outs = [folder / "a.usda", folder / "a.glb", folder / "a.usdz"]
    argv = ["generate", str(preset), *QUICK, "--species", "sugi", "--years", "2", "--length", "0.6",
            "--gltf-mode", "morph", "--json"]
    for o in outs:
        argv += ["-o", str(o)]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(argv) == 0
    return folder, outs, json.loads(buf.getvalue())


@pytest.mark.slow
def test_flags_override_and_multiple_outputs(flags_run):
    tmp_path, outs, summary = flags_run
    assert (summary["spec"]["species"], summary["spec"]["years"], summary["spec"]["length"]) == ("sugi", 2.0, 0.6)
    names = [Path(o["path"]).name for o in summary["outputs"]]
    assert [n for n in names if not n.endswith(".png")] == ["a.usda", "a.glb", "a.usdz"]
    # the .usda's textures sit next to it (the .glb and .usdz carry theirs inside)
    pngs = [Path(o["path"]) for o in summary["outputs"] if o["path"].endswith(".png")]
    assert pngs and all(p.parent == tmp_path / "a_textures" for p in pngs)
    for o in summary["outputs"]:
        assert hashlib.sha256(Path(o["path"]).read_bytes()).hexdigest() == o["sha256"]
    assert set(summary["timings"]) == {"lattice", "simulate", "cracks", "mesh", "appearance", "export"}
    for o in outs:
        problems = validate_file(o)
        assert problems == [], problems


@pytest.fixture(scope="module")
def plain_run(tmp_path_factory):
    """generate with the quick flags and no -q, its stdout and stderr captured
    (not a terminal): (folder, stdout, stderr)."""
    import contextlib
    import io

    folder = tmp_path_factory.mktemp("plain")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        assert main(["generate", *QUICK, "-o", str(folder / "x.usdc"), "-o", str(folder / "x.glb")]) == 0
    return folder, out.getvalue(), err.getvalue()


@pytest.mark.slow
def test_same_seed_byte_identical(plain_run, tmp_path, capsys):
    """A second run of the same inputs (with -q) writes the same bytes as the
    plain run; another seed writes other bytes."""
    a = plain_run[0]
    (tmp_path / "b").mkdir()
    assert main(["generate", *QUICK, "-q", "-o", str(tmp_path / "b" / "x.usdc"),
                 "-o", str(tmp_path / "b" / "x.glb")]) == 0
    for ext in ("usdc", "glb"):
        assert (a / f"x.{ext}").read_bytes() == (tmp_path / "b" / f"x.{ext}").read_bytes()
    (tmp_path / "c").mkdir()
    assert main(["generate", *QUICK, "-q", "--seed", "2", "-o", str(tmp_path / "c" / "x.usdc")]) == 0
    assert (tmp_path / "c" / "x.usdc").read_bytes() != (a / "x.usdc").read_bytes()
    assert capsys.readouterr().out == ""


@pytest.mark.slow
def test_quiet_on_pipe(plain_run):
    _, out, err = plain_run
    assert "wrote" in out and err == ""  # no progress bar when not a terminal


@pytest.mark.slow
def test_gltf_morph_mode_from_cli(flags_run):
    """--gltf-mode morph: the GLB's morph targets on the stable topology, the USD's
    too (the flags run's .usda and morph-mode .glb)."""
    import pygltflib

    _, (usd, glb, _), _ = flags_run
    doc = pygltflib.GLTF2().load(str(glb))
    assert len(doc.meshes) == 1 and len(doc.meshes[0].primitives[0].targets) == 3  # Sections 1..3
    assert validate_file(glb) == [] and validate_file(usd) == []


def _usd_mesh(stage):
    from pxr import UsdGeom

    return UsdGeom.Mesh(stage.GetPrimAtPath(stage.GetDefaultPrim().GetPath().AppendPath("geo/log")))


@pytest.fixture(scope="module")
def timed_run(tmp_path_factory):
    """An animated USD and GLB over 3 years at 6 frames per Section, for the
    --frames-per-section test and as the animation the --age test's static
    assets are compared with."""
    folder = tmp_path_factory.mktemp("timed")
    usd, glb = folder / "t.usdc", folder / "t.glb"
    assert main(["generate", *QUICK, "--years", "3", "--frames-per-section", "6", "-q", "-o", str(usd),
                 "-o", str(glb)]) == 0
    return usd, glb


@pytest.mark.slow
def test_age_writes_static_usd_and_glb(timed_run, tmp_path, capsys):
    """--age Y: every output is one static asset of the Section nearest Y years
    (USD too: no time samples, no animated variant), the same Section in both,
    with the animated run's geometry of that Section."""
    import numpy as np
    import pygltflib
    from pxr import Usd

    from usd_mesh_checks import check_closed_exact

    anim = timed_run[0]  # --frames-per-section 6: Section k at time code 6 k
    s_usd, s_glb = tmp_path / "s.usda", tmp_path / "s.glb"
    assert main(["generate", *QUICK, "--years", "3", "--age", "1.2", "-q",
                 "-o", str(s_usd), "-o", str(s_glb)]) == 0
    k = 1  # Sections at 0, 1, 2, 3 years: 1.2 is nearest Section 1
    stage = Usd.Stage.Open(str(s_usd))
    assert not stage.HasAuthoredTimeCodeRange()
    vset = stage.GetDefaultPrim().GetVariantSets().GetVariantSet("age")
    assert vset.GetVariantSelection() == "years_1_2" and "animated" not in vset.GetVariantNames()
    mesh = _usd_mesh(stage)
    root = stage.GetDefaultPrim()
    assert root.GetAttribute("woodgen:ageYears").Get() == 1.0
    for a in list(mesh.GetPrim().GetAttributes()) + list(root.GetAttributes()):
        assert a.GetNumTimeSamples() == 0, a.GetName()
    check_closed_exact(mesh, Usd.TimeCode.Default())
    a_stage = Usd.Stage.Open(str(anim))
    a_mesh = _usd_mesh(a_stage)
    t = Usd.TimeCode(k * 6)
    np.testing.assert_array_equal(np.asarray(mesh.GetPointsAttr().Get()),
                                  np.asarray(a_mesh.GetPointsAttr().Get(t)))
    np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()),
                                  np.asarray(a_mesh.GetFaceVertexIndicesAttr().Get(t)))
    doc = pygltflib.GLTF2().load(str(s_glb))
    assert doc.asset.extras["sections"] == [k] and not doc.animations
    assert validate_file(s_usd) == [] and validate_file(s_glb) == []


@pytest.mark.slow
def test_frames_per_section_timing_usd_and_glb(timed_run):
    """--frames-per-section N: Section k at time code k*N in USD (24 time codes and
    frames a second) and at k*N/24 s in the GLB's animation."""
    import numpy as np
    import pygltflib
    from pxr import Usd

    usd, glb = timed_run
    stage = Usd.Stage.Open(str(usd))
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == 24
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, 3 * 6)
    usd_times = _usd_mesh(stage).GetPointsAttr().GetTimeSamples()
    assert usd_times == [0, 6, 12, 18]
    doc = pygltflib.GLTF2().load(str(glb))
    assert doc.asset.extras["seconds_per_section"] == 0.25
    blob = doc.binary_blob()

    def keys(acc_index):
        acc = doc.accessors[acc_index]
        view = doc.bufferViews[acc.bufferView]
        return np.frombuffer(blob, "<f4", acc.count, view.byteOffset + (acc.byteOffset or 0))

    root = doc.nodes[0]
    for ch in doc.animations[0].channels:
        j = root.children.index(ch.target.node)
        section = doc.nodes[ch.target.node].extras["section"]
        sampler = doc.animations[0].samplers[ch.sampler]
        times = keys(sampler.input)
        # the node turns on at its Section's USD time code / 24
        assert usd_times[j] / 24 in times.tolist()
        assert section * 6 / 24 in times.tolist()


def test_stages_run_once_in_order_and_share_the_look(tmp_path, monkeypatch):
    """generate visits lattice, simulate, mesh, appearance, export once each, in
    that order; a USD and a GLB of one run share the appearance stage, so the
    last Section's full-size texture set is baked once, and every exporter
    returns the files it wrote."""
    import woodgen.appearance.textures as tx
    from woodgen.pipeline import STAGES, generate

    baked = []
    real = tx.bake

    def counting(mesh, result, spec, size=None, **kw):
        if size is None or size > 16:  # not the kernels' warm-up
            baked.append((mesh.section, size))
        return real(mesh, result, spec, size, **kw)

    monkeypatch.setattr(tx, "bake", counting)
    seen = []
    spec = Spec(nodes=2000, sections=2, years=0.5, segments=32, texture_size=64)
    out = generate(spec, [tmp_path / "a.usda", tmp_path / "a.glb"],
                   progress=lambda stage, done, total: seen.append(stage) if not seen or seen[-1] != stage else None)
    assert tuple(seen) == STAGES == ("lattice", "simulate", "cracks", "mesh", "appearance", "export")
    assert baked.count((2, 64)) == 1, baked  # shared by both files
    assert len(baked) == len(set(baked)), baked  # nothing baked twice
    names = {Path(o["path"]).name for o in out["outputs"]}
    assert {"a.usda", "a.glb"} <= names and any(n.endswith(".png") for n in names)
