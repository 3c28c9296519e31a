"""The default log keeps its bark (issue 28: "defaults that look like a typical log
of the species"). ``Spec.bark`` defaults to 'auto', the species' choice (``default``
in its ``[bark]`` table, 'on' for every bundled species), so a spec, preset or
``woodgen generate`` that says nothing of bark makes a log in bark; ``--no-bark``,
``bark = 'off'`` and ``'peeled'`` give the wood-only log.

Here the default (no bark argument anywhere) is checked on real outputs: a bark
label with area at Section 0 on the mesh, the USD ``bark`` subset and the glTF
``_LABEL`` 3; closed meshes at every Section in both topologies; the Khronos glTF
validator (no error, no warning) and the USD checks the suite uses (woodgen's
validators, the closed-and-exact mesh check at every time sample); same seed, same
bytes; and the debarked log beside it. Mesh and export tests use the synthetic
simulation (real lattice, hand-made checks) at 2,000 nodes and 64 px textures; the
CLI test runs the real simulation at 2,000 nodes x 2 Sections."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from woodgen.mesh.builder import build_meshes
from woodgen.mesh.labels import BARK
from woodgen.species import species_keys
from woodgen.spec import Spec

from synthetic_simulation import synthetic_result
from test_bark import _open_edges

ROOT = Path(__file__).resolve().parent.parent
SPECIES = species_keys()

#: The sweep: each species with its own diameter, age and seed (species x diameter
#: x age x seed covered in a zip, not a product, to stay small).
DIAMETERS = (0.2, 0.4, 0.3)
YEARS = (0.5, 3.0, 8.0)
SWEEP = [(sp, DIAMETERS[i % 3], YEARS[(i // 2) % 3], 1 + 3 * i) for i, sp in enumerate(SPECIES)]
SMALL = dict(nodes=2000, sections=2, segments=40, crack_detail=12, texture_size=64)


def _default(species, diameter, years, seed, **kw) -> Spec:
    """The species' default log at this size, age and seed: no bark argument."""
    return Spec(species=species, diameter=diameter, length=2.5 * diameter, years=years, seed=seed, **(SMALL | kw))


def _areas(v, faces):
    return 0.5 * np.linalg.norm(np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]]), axis=1)


# --------------------------------------------------------------------------
# the spec, the presets and the CLI


def test_every_species_defaults_to_bark():
    for sp in SPECIES:
        spec = Spec(species=sp)
        assert spec.bark == "auto"
        fig = spec.resolved_bark()
        assert fig is not None and fig["thickness"] > 0, sp
        for off in ("off", "peeled"):
            assert spec.replace(bark=off).resolved_bark() is None
        assert spec.simulation_key() != spec.replace(bark="off").simulation_key()


@pytest.mark.parametrize("preset", sorted(p.name for p in (ROOT / "samples").glob("*.toml")))
def test_presets_keep_the_bark_unless_they_say_off(preset, tmp_path):
    path = ROOT / "samples" / preset
    data = tomllib.loads(path.read_text())
    if preset == "farm.toml":  # woodgen batch's farm file, not a log preset
        data = {k: v for k, v in data.items() if k in {f for f in Spec().to_dict()} and not isinstance(v, list)}
    spec = Spec.from_mapping(data, preset)
    assert (spec.resolved_bark() is None) == (data.get("bark", "auto") in ("off", "peeled"))
    for off in ("off", "peeled"):
        assert Spec.from_mapping(dict(data, bark=off), preset).resolved_bark() is None


def test_cli_default_and_bark_flags():
    import argparse

    from woodgen_cli.common import add_spec_flags, spec_from_args

    p = argparse.ArgumentParser()
    add_spec_flags(p)
    assert spec_from_args(p.parse_args([])).bark == "auto"
    assert spec_from_args(p.parse_args([])).resolved_bark() is not None
    assert spec_from_args(p.parse_args(["--no-bark"])).resolved_bark() is None
    assert spec_from_args(p.parse_args(["--bark", "off"])).resolved_bark() is None
    assert spec_from_args(p.parse_args(["--bark", "peeled"])).resolved_bark() is None
    assert spec_from_args(p.parse_args(["--bark"])).resolved_bark() is not None


@pytest.mark.parametrize("args,msg", [
    (["--bark", "sometimes"], "bark must be one of auto, on, off, peeled, got 'sometimes'"),
    (["--bark", ""], "bark must be one of auto, on, off, peeled"),
])
def test_cli_bad_bark_is_one_line(cli, tmp_path, args, msg):
    r = cli("generate", *args, "--nodes", "2000", cwd=tmp_path)
    err = r.stderr.strip()
    assert r.returncode == 2 and msg in err and len(err.splitlines()) == 1, err
    assert not any(tmp_path.iterdir())


def test_preset_bad_bark_is_one_line(cli, tmp_path):
    (tmp_path / "p.toml").write_text('bark = "maybe"\nnodes = 2000\n')
    r = cli("generate", "p.toml", cwd=tmp_path)
    err = r.stderr.strip()
    assert r.returncode == 2 and "bark must be one of auto, on, off, peeled, got 'maybe'" in err, err
    assert len(err.splitlines()) == 1


# --------------------------------------------------------------------------
# the mesh: bark at Section 0, closed at every Section, both topologies


@pytest.fixture(scope="module")
def runs():
    """Synthetic simulations of the sweep, made once a species."""
    return {sp: synthetic_result(_default(sp, d, y, s), n_cracks=3) for sp, d, y, s in SWEEP}


@pytest.mark.parametrize("topology", ["stable", "varying"])
@pytest.mark.parametrize("species,diameter,years,seed", SWEEP)
def test_default_log_has_bark_and_stays_closed(runs, species, diameter, years, seed, topology):
    spec = _default(species, diameter, years, seed, topology=topology)
    seq = build_meshes(runs[species], spec)
    assert len(seq.meshes) == spec.sections + 1
    for m in seq.meshes:
        assert _open_edges(m) == 0, (species, m.section, topology)
    m0 = seq.meshes[0]
    bark = m0.face_label == BARK
    a = _areas(m0.vertices, m0.faces)
    side = np.pi * diameter * 2.5 * diameter
    # Section 0: nothing has fallen yet; the bark covers most of the side
    assert a[bark].sum() > 0.5 * side, (a[bark].sum(), side)
    assert m0.meta["atlas"].island(("bark",)) is not None
    if topology == "varying":
        return
    # the debarked log beside it: wood only, closed
    off = build_meshes(runs[species], spec.replace(bark="off"))
    for m in off.meshes:
        assert not np.any(m.face_label == BARK) and not np.any(m.vertex_label == BARK)
        assert _open_edges(m) == 0
    assert off.meshes[0].meta["atlas"].island(("bark",)) is None


# --------------------------------------------------------------------------
# export: labels read back, validators, same bytes


#: Two of the sweep's logs (a conifer and a hardwood, 0.2 and 0.3 m) written to USD and
#: glTF, in bark (twice, for the bytes) and debarked.
EXPORT = [next(c for c in SWEEP if c[0] == sp) for sp in ("akamatsu", "hinoki")]


def _write(spec, run, folder: Path, shader_attributes=True) -> dict:
    from woodgen.appearance.stage import look
    from woodgen.export import gltf, usd

    folder.mkdir(parents=True, exist_ok=True)
    seq = build_meshes(run, spec)
    lk = look(run, seq, spec, usd.look_request(run, seq, spec))
    usd.write(seq, spec, folder / "log.usda", result=run, look=lk)
    lk = look(run, seq, spec, gltf.look_request(run, seq, spec, section=0))
    gltf.write(seq, spec, folder / "log.glb", result=run, look=lk, section=0, shader_attributes=shader_attributes)
    return {"seq": seq, "usda": folder / "log.usda", "glb": folder / "log.glb"}


@pytest.fixture(scope="module")
def written(runs, tmp_path_factory):
    d = tmp_path_factory.mktemp("bark_default")
    out = {}
    for sp, dia, y, s in EXPORT:
        spec = _default(sp, dia, y, s)
        out[sp] = {"spec": spec, "a": _write(spec, runs[sp], d / sp / "a"),
                   "off": _write(spec.replace(bark="off"), runs[sp], d / sp / "off")}
    sp = EXPORT[0][0]
    out[sp]["b"] = _write(out[sp]["spec"], runs[sp], d / sp / "b")
    return out


EXPORT_IDS = [e[0] for e in EXPORT]


@pytest.mark.parametrize("species", EXPORT_IDS)
def test_usd_bark_subset_at_section_0(written, species):
    from pxr import Usd, UsdGeom

    w = written[species]
    for kind, has in (("a", True), ("off", False)):
        stage = Usd.Stage.Open(str(w[kind]["usda"]))
        mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
        subsets = {s.GetPrim().GetName(): s for s in UsdGeom.Subset.GetAllGeomSubsets(mesh)}
        m0 = w[kind]["seq"].meshes[0]
        times = sorted(mesh.GetPointsAttr().GetTimeSamples()) or [Usd.TimeCode.Default()]
        t0 = times[0]
        # the subsets are a fixed family (a partition of the faces): the debarked
        # log's bark subset is there, empty
        idx = np.asarray(subsets["bark"].GetIndicesAttr().Get(t0))
        if not has:
            assert len(idx) == 0, kind
            continue
        np.testing.assert_array_equal(np.sort(idx), np.flatnonzero(m0.face_label == BARK))
        pts = np.asarray(mesh.GetPointsAttr().Get(t0), float)
        fvi = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(t0))
        counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(t0))
        assert np.all(counts == 3)
        tri = fvi.reshape(-1, 3)
        assert _areas(pts, tri[idx]).sum() > 0.0


@pytest.mark.parametrize("species", EXPORT_IDS)
def test_usd_round_trip_of_the_default_log(written, species):
    """Every Section of the default log read back: points, faces and the surface
    labels (bark among them) as built."""
    from pxr import Usd, UsdGeom

    from usd_mesh_checks import per_corner

    w = written[species]["a"]
    stage = Usd.Stage.Open(str(w["usda"]))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(stage.GetDefaultPrim().GetPath().AppendPath("geo/log")))
    fps = written[species]["spec"].frames_per_section
    for m in w["seq"].meshes:
        t = Usd.TimeCode(m.section * fps)
        wv, wf = m.welded()
        np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get(t)), wv, atol=2e-7)
        np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get(t)), wf.ravel())
        np.testing.assert_array_equal(per_corner(mesh, "surfaceLabel", t), np.repeat(m.face_label, 3))
    assert np.any(w["seq"].meshes[0].face_label == BARK)


@pytest.mark.parametrize("species", EXPORT_IDS)
def test_gltf_label_3_at_section_0(written, species):
    from glb_reader import Glb

    w = written[species]
    for kind, has in (("a", True), ("off", False)):
        g = Glb(w[kind]["glb"])
        found = 0.0
        for mesh in g.doc["meshes"]:
            for prim in mesh["primitives"]:
                p = g.primitive(prim)
                lab = np.rint(np.asarray(p["_LABEL"]).reshape(-1)).astype(int)
                tri = p["indices"]
                on = np.all(lab[tri] == BARK, axis=1)
                found += _areas(np.asarray(p["POSITION"], float), tri[on]).sum()
        assert (found > 0.0) == has, (kind, found)


@pytest.mark.parametrize("kind", ["a", "off"])
@pytest.mark.parametrize("species", EXPORT_IDS)
def test_khronos_validator_no_error_no_warning(written, species, kind):
    from woodgen.tools.gltf_validator import validator_report

    available, report = validator_report(written[species][kind]["glb"])
    assert available, report
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


@pytest.mark.parametrize("kind", ["a", "off"])
@pytest.mark.parametrize("species", EXPORT_IDS)
def test_usd_checks_clean(written, species, kind):
    from pxr import Usd, UsdGeom

    from usd_mesh_checks import check_closed_exact, sample_times
    from woodgen.tools.validate import check_file

    path = written[species][kind]["usda"]
    report = check_file(path)
    assert report.problems == [], report.problems
    stage = Usd.Stage.Open(str(path))
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert meshes
    for mesh in meshes:
        for t in sample_times(mesh):
            check_closed_exact(mesh, t)


def test_same_seed_same_bytes(written):
    species = EXPORT[0][0]
    a, b = written[species]["a"], written[species]["b"]
    assert a["usda"].read_bytes() == b["usda"].read_bytes()
    assert a["glb"].read_bytes() == b["glb"].read_bytes()
    ta = sorted(p.name for p in a["usda"].parent.glob("log_textures/*"))
    assert ta and ta == sorted(p.name for p in b["usda"].parent.glob("log_textures/*"))
    for name in ta:
        assert (a["usda"].parent / "log_textures" / name).read_bytes() == \
            (b["usda"].parent / "log_textures" / name).read_bytes()
    assert a["glb"].read_bytes() != written[species]["off"]["glb"].read_bytes()


# --------------------------------------------------------------------------
# woodgen generate, end to end (the real simulation)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """``woodgen generate`` with no bark flag and with --no-bark: GLB files of a
    2,000-node, 2-Section log (the flags' parsing, --bark off and peeled included,
    is test_cli_default_and_bark_flags'; the bytes' determinism test_same_seed_same_bytes')."""
    from woodgen_cli.main import main

    d = tmp_path_factory.mktemp("generate")
    base = ["generate", "--nodes", "2000", "--sections", "2", "--years", "2", "--texture-size", "64",
            "--seed", "3"]
    out = {}
    for name, extra in (("default", []), ("no_bark", ["--no-bark"])):
        (d / name).mkdir()
        assert main([*base, *extra, "-q", "-o", str(d / name / "log.glb")]) == 0
        out[name] = d / name / "log.glb"
    return out


def _metadata(path) -> dict:
    from glb_reader import Glb

    return Glb(path).doc


def test_generate_default_has_bark_and_no_bark_is_wood_only(generated):
    from woodgen.tools.gltf_validator import validator_report

    for name in ("default", "no_bark"):
        available, report = validator_report(generated[name])
        assert available, report
        assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, \
            report["issues"]["messages"]
    default, wood = _metadata(generated["default"]), _metadata(generated["no_bark"])
    assert default["asset"]["extras"]["spec"]["bark"] == "auto"
    assert wood["asset"]["extras"]["spec"]["bark"] == "off"
    # the nodes carry the share of the bark still attached; the debarked log has no bark
    assert "bark_attached" in json.dumps(default["nodes"]) and "bark_attached" not in json.dumps(wood["nodes"])
    assert generated["default"].read_bytes() != generated["no_bark"].read_bytes()


# --------------------------------------------------------------------------
# levels of detail of the default log


@pytest.fixture(scope="module")
def lods():
    from woodgen.mesh.lod import DEFAULT_RATIOS, build_lods

    spec = _default("hinoki", 0.25, 3.0, 5, segments=128)
    meshes = build_meshes(synthetic_result(spec, n_cracks=4), spec, "stable")
    return meshes, build_lods(meshes, DEFAULT_RATIOS)


def test_lods_of_the_default_log_are_closed_and_keep_the_bark(lods):
    from woodgen.mesh.labels import CRACK, KNOT
    from woodgen.mesh.lod import is_closed

    meshes, levels = lods
    assert len(levels) == 4 and levels[0] is meshes
    for k, lv in enumerate(levels):
        for m, m0 in zip(lv.meshes, meshes.meshes):
            assert is_closed(m), (k, m.section)
            assert (m.vertex_label[m.faces] == m.face_label[:, None]).all()
            if k < len(levels) - 1:  # the simplified levels keep the bark's faces
                present0 = set(np.unique(m0.face_label).tolist())
                assert set(np.unique(m.face_label).tolist()) - {KNOT} == present0 - {KNOT}, k
                assert BARK in present0
    assert len(levels[1].meshes[-1].faces) < len(meshes.meshes[-1].faces)


def test_lods_of_the_default_log_fall_with_their_level_and_the_floor_is_the_prism(lods):
    """Levels 1 and 2 of the log in bark within 27 % and 10 % of level 0 (the
    bark shells are rebuilt from fewer of their own vertices, woodgen.mesh.lod;
    the 1/4 and 1/16 of a debarked log are not reached: level 2 is about 9 %),
    falling with the level; the floor is the textured prism of the wood's
    outline (the bark is in its texture, not in faces of its own)."""
    from woodgen.mesh.lod import FLOOR_TRIANGLES

    meshes, levels = lods
    for i, m0 in enumerate(meshes.meshes):
        counts = [len(lv.meshes[i].faces) for lv in levels]
        assert counts == sorted(counts, reverse=True) and len(set(counts)) == 4, counts
        assert counts[1] <= 0.27 * counts[0] and counts[2] <= 0.10 * counts[0], counts
        assert counts[3] <= 1.1 * FLOOR_TRIANGLES, counts
        assert not np.any(levels[-1].meshes[i].face_label == BARK)
