"""Levels of detail (woodgen.mesh.lod, woodgen.export.lod_usd, woodgen.export.gltf).

Geometry over a sweep (species, diameters, ages, seeds, both topologies) on the
synthetic simulation (real lattice, hand-made radial checks: fast): triangle
counts against the targets, closed welded surfaces, labels and UV islands kept,
silhouette deviation from level 0, no flipped faces at any Section of the stable
topology. Export: the USD 'lod' variant set (single and payload layouts, with age
variants) and the glTF level files read back, validators clean, the CLI flag.
"""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from synthetic_simulation import synthetic_result
from woodgen import Spec, WoodgenError
from woodgen.mesh import CRACK, END, KNOT, SIDE, build_meshes
from woodgen.mesh.lod import (DEFAULT_RATIOS, FLOOR_TRIANGLES, build_lods, check_ratios,
                              default_ratios, deviation, flipped_faces, is_closed)

#: (species, diameter m, years, seed, topology, cracks)
SWEEP = [
    ("hinoki", 0.30, 5.0, 1, "stable", 5),
    ("white_oak", 0.45, 8.0, 21, "stable", 7),
    ("norway_spruce", 0.20, 2.0, 7, "stable", 3),
    ("sugi", 0.25, 4.0, 3, "varying", 4),
]
#: Bounds of the silhouette deviation (Hausdorff distance of the outer surface,
#: side and ends, to the other level's surface) per level, as a fraction of the
#: diameter.
SILHOUETTE = {1: 0.02, 2: 0.05, 3: 0.06}


def _case(species, diameter, years, seed, topology, cracks):
    # debarked: the triangle budgets, label sets and the floor prism here are the
    # wood's; the default log's bark shells do not yet decimate to 1/16 nor reach the
    # floor (tests/test_bark_default.py, test_lods_of_the_default_log_*)
    spec = Spec(species=species, diameter=diameter, years=years, seed=seed, nodes=4000,
                sections=3, texture_size=64, segments=256, bark="off")
    result = synthetic_result(spec, n_cracks=cracks)
    meshes = build_meshes(result, spec, topology)
    return spec, result, meshes, build_lods(meshes, DEFAULT_RATIOS)


@pytest.fixture(scope="module", params=SWEEP, ids=lambda c: f"{c[0]}-{c[1]}m-{c[2]}y-s{c[3]}-{c[4]}")
def case(request):
    return _case(*request.param)


def test_triangle_counts(case):
    _, _, meshes, levels = case
    assert len(levels) == len(DEFAULT_RATIOS) and levels[0] is meshes
    for i, m0 in enumerate(meshes.meshes):
        n0 = len(m0.faces)
        counts = [len(lv.meshes[i].faces) for lv in levels]
        for k, ratio in enumerate(DEFAULT_RATIOS[1:-1], 1):
            # 1/4 and 1/16 (never under the floor): the simplifier stops at the
            # target or a few triangles under it (collapses remove two at a time;
            # the wall repairs drop pairs)
            target = max(FLOOR_TRIANGLES, round(ratio * n0))
            assert 0.9 * target <= counts[k] <= 1.02 * target + 2, (k, counts, n0)
        # the floor level: the textured prism of about FLOOR_TRIANGLES triangles
        # (side strips and two end polygons, 4 k - 4 triangles for k outline points)
        assert 0.9 * FLOOR_TRIANGLES <= counts[-1] <= 1.05 * FLOOR_TRIANGLES, counts
        assert counts[:-1] == sorted(counts[:-1], reverse=True) and counts[1] < n0
        assert counts[-1] < counts[1], counts


def test_closed_at_every_section(case):
    _, _, meshes, levels = case
    for k, lv in enumerate(levels):
        for m in lv.meshes:
            assert is_closed(m), f"level {k} Section {m.section}"
            tm = m.to_trimesh(welded=True)
            assert tm.is_watertight and tm.is_winding_consistent, f"level {k} Section {m.section}"
            assert tm.volume > 0


def test_labels_and_islands_kept(case):
    _, _, meshes, levels = case
    for k, lv in enumerate(levels[1:], 1):
        for m, m0 in zip(lv.meshes, meshes.meshes):
            src = m.meta["lod_source"]
            present0 = set(np.unique(m0.face_label).tolist())
            if meshes.stable or m0.meta["cracks"]:
                assert CRACK in present0
            if k == len(levels) - 1:  # the floor: side and ends, checks and knots in the texture only
                present0 -= {CRACK, KNOT}
            # a knot's few faces may collapse at a coarse level (the texture draws it)
            present = set(np.unique(m.face_label).tolist())
            assert present - {KNOT} == present0 - {KNOT} and present <= present0 and present0 >= {SIDE, END}
            # every triangle lies in one label and one UV island: its three corners
            # are original vertices of that label and, for crack walls, of one crack
            # and one wall side
            assert (m.vertex_label[m.faces] == m.face_label[:, None]).all()
            cid = np.asarray(m0.meta["crack_id"])[src][m.faces]
            assert (cid == cid[:, :1]).all()
            side = np.asarray(m0.meta["wall_side"])[src][m.faces]
            assert (side[m.face_label == CRACK] == side[m.face_label == CRACK][:, :1]).all()
            # the kept vertices carry their original attributes unchanged
            np.testing.assert_array_equal(m.uv, m0.uv[src])
            np.testing.assert_array_equal(m.vertices, m0.vertices[src])


def test_silhouette_deviation(case):
    spec, _, meshes, levels = case
    for k, lv in enumerate(levels[1:], 1):
        for i in (len(meshes.meshes) - 1,):
            d = deviation(lv.meshes[i], meshes.meshes[i], samples=1000, labels=(SIDE, END))
            assert d <= SILHOUETTE[k] * spec.diameter, (k, i, d / spec.diameter)


def test_valid_at_every_section(case):
    """Stable: one face list serves every Section, and no face points against level
    0's surface at any Section beyond a sliver (0.1 % of the area) and level 0's
    own count; varying: each Section simplified on its own, the same bounds."""
    _, _, meshes, levels = case
    for k, lv in enumerate(levels[1:], 1):
        if meshes.stable:
            assert all(m.faces is lv.meshes[0].faces for m in lv.meshes)
        for m, m0 in zip(lv.meshes, meshes.meshes):
            count, area = flipped_faces(m, m0)
            count0, area0 = flipped_faces(m0, m0)
            assert area <= max(1e-3, 2 * area0), (k, m.section, count, area)
            # no more flipped triangles than level 0 has there (the stable topology's
            # own, at early Sections)
            assert count <= count0, (k, m.section, count, count0)


def test_deterministic():
    a = _case(*SWEEP[2])[3]
    b = _case(*SWEEP[2])[3]
    for la, lb in zip(a, b):
        for ma, mb in zip(la.meshes, lb.meshes):
            np.testing.assert_array_equal(ma.faces, mb.faces)


@pytest.mark.parametrize("bad", [(), (0.5,), (1.0, 0.5, 0.5), (1.0, 1.5), (1.0, -0.1), ("x",),
                                 (1.0, 0.5, 0.3, 0.2, 0.1, 0.05, 0.01)])
def test_bad_ratios(bad):
    with pytest.raises(WoodgenError):
        check_ratios(bad)


def test_spec_lods():
    assert Spec().lods == 1 and default_ratios(4) == DEFAULT_RATIOS
    for bad in (0, 5, 2.5, True, "2"):
        with pytest.raises(WoodgenError):
            Spec(lods=bad)


@pytest.mark.parametrize("value, message", [("0", "lods must be a whole number in [1, 4]"),
                                            ("9", "lods must be a whole number in [1, 4]"),
                                            ("many", "'lods' has a bad value 'many'")])
def test_cli_bad_lods_one_line(value, message, capsys, tmp_path, monkeypatch):
    from woodgen_cli.main import main

    monkeypatch.chdir(tmp_path)
    code = main(["generate", "--lods", value, "-o", "x.glb"])
    err = capsys.readouterr().err
    assert code == 2 and err.strip().count("\n") == 0 and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_cli_lods_none():
    from woodgen_cli.common import _lods

    assert _lods("none") == 1 and _lods("4") == 4 and _lods("x") == "x"


# export ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A stable 3-Section log at --lods 4 as USD (single .usda; payload .usdc with
    age variants) and GLB."""
    from woodgen.appearance.stage import look as appearance_look
    from woodgen.export import exporter_for, output_files

    spec, result, meshes, levels = _case(*SWEEP[0])
    spec = spec.replace(lods=4, age_variants=(1.0, 4.0))
    out = tmp_path_factory.mktemp("lods")
    paths = {"single": out / "log.usda", "payload": out / "logp.usdc", "glb": out / "log.glb"}
    written = {}
    for key, p in paths.items():
        s = spec.replace(layout="payload") if key == "payload" else spec
        fmt = exporter_for(p)
        look = appearance_look(result, meshes, s, fmt.look_request(result, meshes, s))
        written[key] = [str(x) for x in fmt.write(meshes, s, p, result=result, look=look)]
        declared = [str(f.path) for f in output_files(p, s) if not f.folder]
        assert set(declared) <= set(written[key]), (declared, written[key])
    return spec, meshes, levels, paths, written, result


def test_glb_files_per_level(exported):
    from woodgen.export.gltf_format import lod_path

    spec, meshes, levels, paths, written, *_ = exported
    assert written["glb"] == [str(paths["glb"])] + [str(lod_path(paths["glb"], k)) for k in (1, 2, 3)]
    for k in range(4):
        p = paths["glb"] if k == 0 else lod_path(paths["glb"], k)
        doc = _glb_json(p)
        # nodes layout: one mesh per written Section; each holds that Section's level-k faces
        by_section = {n["extras"]["section"]: doc["meshes"][n["mesh"]] for n in doc["nodes"] if "mesh" in n}
        for m in levels[k].meshes:
            tris = sum(doc["accessors"][prim["indices"]]["count"] // 3
                       for prim in by_section[m.section]["primitives"])
            # Draco (the default) drops a triangle whose corners become one point on
            # its 14-bit grid with equal attributes (a sliver under 0.06 mm: a narrow
            # check mouth cut by a stem-form plane, 2 of 6,638 here); the accessors
            # count what a loader decodes. At most 1 in 1,000 (or 2) may go.
            assert 0 <= len(m.faces) - tris <= max(2, len(m.faces) // 1000), (k, m.section, tris)


def test_glb_validator_clean(exported):
    from woodgen.tools.gltf_validator import validate_gltf_file

    _, _, _, paths, written, *_ = exported
    for p in written["glb"]:
        available, problems = validate_gltf_file(p)
        if not available:
            pytest.skip(problems[0])
        assert problems == [], (p, problems)


@pytest.mark.parametrize("key", ["single", "payload"])
def test_usd_lod_variant_set(exported, key):
    from pxr import Usd, UsdGeom

    spec, meshes, levels, paths, *_ = exported
    stage = Usd.Stage.Open(str(paths[key]))
    root = stage.GetDefaultPrim()
    lod = root.GetVariantSets().GetVariantSet("lod")
    assert lod.GetVariantNames() == ["lod0", "lod1", "lod2", "lod3"]
    assert lod.GetVariantSelection() == "lod0"
    age = root.GetVariantSets().GetVariantSet("age")
    assert len(age.GetVariantNames()) == 3  # animated + two ages
    last_time = Usd.TimeCode(stage.GetEndTimeCode())
    for k in range(4):
        lod.SetVariantSelection(f"lod{k}")
        for name in age.GetVariantNames():
            age.SetVariantSelection(name)
            shown = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
            assert len(shown) == 1, (k, name, shown)
            mesh = UsdGeom.Mesh(shown[0])
            t = last_time if name == "animated" else Usd.TimeCode.Default()
            counts = mesh.GetFaceVertexCountsAttr().Get(t)
            pts = mesh.GetPointsAttr().Get(t)
            m = levels[k].meshes[-1]
            assert len(counts) == len(m.faces), (k, name)
            assert len(pts) == len(m.welded()[0]), (k, name)
    # the age variants move the level's points (Section 1 against the last one)
    lod.SetVariantSelection("lod2")
    age.SetVariantSelection(age.GetVariantNames()[1])
    mesh = UsdGeom.Mesh([p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)][0])
    a = np.asarray(mesh.GetPointsAttr().Get())
    age.SetVariantSelection("animated")
    b = np.asarray(mesh.GetPointsAttr().Get(last_time))
    assert a.shape == b.shape and not np.array_equal(a, b)


@pytest.mark.parametrize("key", ["single", "payload"])
def test_usd_validator_clean(exported, key):
    from woodgen.tools.validate import validate_usd

    _, _, _, paths, *_ = exported
    assert validate_usd(paths[key]) == []


def _glb_json(path) -> dict:
    raw = open(path, "rb").read()
    n = struct.unpack("<I", raw[12:16])[0]
    return json.loads(raw[20:20 + n])


def test_lods_without_meshoptimizer_refused_before_the_run(tmp_path, capsys, monkeypatch):
    """Without meshoptimizer (the 'meshopt' extra), --lods 4 fails in one line
    before any work and writes nothing; --lods 1 does not need it."""
    import sys

    from woodgen_cli.main import main

    monkeypatch.setitem(sys.modules, "meshoptimizer", None)  # import raises ImportError
    monkeypatch.setitem(sys.modules, "meshoptimizer._loader", None)
    out = tmp_path / "a.usda"
    assert main(["generate", "--lods", "4", "-q", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "meshoptimizer" in err[0] and "woodgen[meshopt]" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_glb_levels_encode_atlases_once_same_bytes(exported, tmp_path):
    """The level files of one --lods run share the encoded WebP atlases
    (gltf.write's image cache); each is byte-identical to the file that level
    written on its own (its own encode), and the image bytes are the same in every
    level file."""
    from woodgen.appearance.stage import look as appearance_look
    from woodgen.export import gltf
    from woodgen.export.gltf_format import lod_path

    spec, meshes, levels, paths, written, result = exported
    look = appearance_look(result, meshes, spec, gltf.look_request(result, meshes, spec))
    images = []
    for k in (1, 3):
        alone = tmp_path / f"alone_{k}.glb"
        gltf.write(levels[k], spec.replace(lods=1), alone, result=result, look=look.for_level(levels[k]))
        assert alone.read_bytes() == lod_path(paths["glb"], k).read_bytes(), k
    for k in range(4):
        p = paths["glb"] if k == 0 else lod_path(paths["glb"], k)
        raw = p.read_bytes()
        doc = _glb_json(p)
        n = struct.unpack("<I", raw[12:16])[0]
        bin_start = 20 + n + 8
        views = [doc["bufferViews"][im["bufferView"]] for im in doc["images"]]
        assert [im["mimeType"] for im in doc["images"]] == ["image/webp"] * 3
        images.append([raw[bin_start + v.get("byteOffset", 0):bin_start + v.get("byteOffset", 0) + v["byteLength"]]
                       for v in views])
    assert all(im == images[0] for im in images[1:])
    assert all(b[:4] == b"RIFF" and b[8:12] == b"WEBP" for b in images[0])
    # one encode per atlas for the whole chain of four files
    from woodgen.export import gltf_codecs

    calls = []
    real = gltf_codecs.webp_bytes
    gltf_codecs.webp_bytes = lambda *a, **kw: calls.append(1) or real(*a, **kw)
    try:
        again = gltf.write(meshes, spec, tmp_path / "again.glb", result=result, look=look)
    finally:
        gltf_codecs.webp_bytes = real
    assert len(again) == 4 and len(calls) == 3
    for p, q in zip(again, written["glb"]):
        assert p.read_bytes() == open(q, "rb").read()


def test_floor_level_is_a_textured_prism(case):
    """The floor level: side and end faces only, made of level 0's own vertices
    (their UVs), each end face one polygon of the outline's points, each triangle
    within one UV island (the side, or one end)."""
    _, _, meshes, levels = case
    floor = levels[-1]
    for m, m0 in zip(floor.meshes, meshes.meshes):
        assert set(np.unique(m.face_label).tolist()) == {SIDE, END}
        end = m.face_label == END
        x = m.vertices[m.faces, 0]
        assert (np.sign(x[end]) == np.sign(x[end][:, :1])).all()  # one end per triangle
        # the end triangles lie in the end planes (no inner end-face vertices)
        assert np.allclose(np.abs(x[end]), np.abs(m0.vertices[:, 0]).max())
        ends = end.sum()
        sides = (~end).sum()
        # 4 k - 4 triangles for k outline points and two rims: 2 k side, k - 2 a cap
        # (each band between rows: up to 2 more where a check's mouth lies at the UV
        # seam and the band is closed across it, and a rim one point longer there)
        k = ends // 2 + 2
        bands = len(np.unique(np.round(m.vertices[m.vertex_label == SIDE, 0], 6))) - 1
        assert abs(sides - 2 * k * bands) <= 2 * bands, (sides, k, bands)


def test_levels_are_computed_in_the_mesh_stage(tmp_path, monkeypatch):
    """A --lods run computes its levels once, while the mesh stage runs (its
    seconds count there, not under export), and the writers reuse them."""
    from woodgen.mesh import lod
    from woodgen.pipeline import generate

    stage, calls = [], []
    real = lod.build_lods

    def recording(meshes, ratios=DEFAULT_RATIOS):
        calls.append(stage[-1])
        return real(meshes, ratios)

    monkeypatch.setattr(lod, "build_lods", recording)
    spec = Spec(nodes=2000, sections=2, years=0.5, segments=64, texture_size=64, lods=4)
    out = generate(spec, [tmp_path / "a.usda", tmp_path / "a.glb"],
                   progress=lambda s, done, total: stage.append(s))
    assert calls == ["mesh"]
    names = {p.split("/")[-1] for p in (o["path"] for o in out["outputs"])}
    assert {"a.glb", "a_lod1.glb", "a_lod2.glb", "a_lod3.glb"} <= names
