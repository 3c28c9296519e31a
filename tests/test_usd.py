"""USD export: the written files read back with pxr (synthetic meshes, see conftest_usd)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import woodgen  # noqa: F401  registers the schema plugin
from conftest_usd import CRACK_OPENS, synthetic_result, synthetic_sequence
from usd_mesh_checks import check_closed_exact, per_corner
from woodgen import Spec, WoodgenError
from woodgen.appearance.colour import mean_lightness_chroma
from woodgen.export import exporter_for
from woodgen.export import usd
from woodgen.export.usd import (ANIMATED_VARIANT, payload_path, stage_frame, variant_name,
                                write_usdz_archive)
from woodgen.io import sha256_file
from woodgen.mesh.labels import CRACK, END, SIDE

from pxr import Sdf, Usd, UsdGeom, UsdShade  # noqa: E402

N_SECTIONS = 5
YEARS = 2.0
AGES = (0.0, 0.6, 2.0)


def make(topology="varying", **kw):
    seq = synthetic_sequence(N_SECTIONS, YEARS, topology=topology)
    spec = Spec(nodes=2000, sections=N_SECTIONS - 1, years=YEARS, topology=topology, texture_size=256,
                age_variants=AGES, **kw)
    return seq, synthetic_result(spec, seq), spec


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    """name -> (path, meshes, result, spec) for the modes the tests read back."""
    d = tmp_path_factory.mktemp("usd")
    modes = {
        "varying_usda": ("varying", "log.usda", {}),
        "varying_usdc": ("varying", "logc.usdc", {}),
        "stable_usda": ("stable", "stable.usda", {}),
        "zup_cm": ("stable", "zup.usda", {"up_axis": "Z", "meters_per_unit": 0.01}),
        "fps3_varying": ("varying", "fps3.usda", {"frames_per_section": 3}),
        "fps3_stable": ("stable", "fps3s.usdc", {"frames_per_section": 3}),
        "payload": ("varying", "pl.usda", {"layout": "payload"}),
        "usdz": ("stable", "pkg.usdz", {}),
        "usdz_payload": ("varying", "pkgp.usdz", {"layout": "payload"}),
    }
    res = {}
    for name, (topo, fname, kw) in modes.items():
        seq, result, spec = make(topo, **kw)
        p = d / fname
        usd.write(seq, spec, p, result=result)
        res[name] = (p, seq, result, spec)
    return res


def open_stage(p):
    stage = Usd.Stage.Open(str(p))
    assert stage, p
    return stage


def mesh_of(stage):
    root = stage.GetDefaultPrim()
    return UsdGeom.Mesh(stage.GetPrimAtPath(root.GetPath().AppendPath(Sdf.Path("geo/log"))))


def welded_points(m):
    """The mesh builder's topological vertices (builder frame) and each split vertex's one."""
    v, f = m.welded()
    return v, f


@pytest.mark.parametrize("name", ["varying_usda", "varying_usdc", "stable_usda", "usdz", "payload"])
def test_every_section_matches_mesh_builder(out, name):
    """Shared points (the welded mesh), the welded faces, and every primvar per
    face corner equal to the builder's split-vertex data, at every Section."""
    p, seq, result, spec = out[name]
    stage = open_stage(p)
    mesh = mesh_of(stage)
    assert mesh, "mesh prim missing"
    fps = spec.frames_per_section
    samples = mesh.GetPointsAttr().GetTimeSamples()
    assert [t for t in samples if t % fps == 0] == [float(m.section * fps) for m in seq.meshes]
    for m in seq.meshes:
        t = Usd.TimeCode(m.section * fps)
        pts = np.asarray(mesh.GetPointsAttr().Get(t))
        wv, wf = welded_points(m)
        assert len(pts) == len(wv) < len(m.vertices)  # shared, not split
        np.testing.assert_allclose(pts, wv, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get(t)), wf.ravel())
        np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexCountsAttr().Get(t)),
                                      np.full(len(m.faces), 3))
        check_closed_exact(mesh, t)
        corners = m.faces.ravel()
        np.testing.assert_allclose(per_corner(mesh, "normals", t), m.normals[corners], atol=1e-6)
        np.testing.assert_array_equal(per_corner(mesh, "st", t), m.uv[corners])
        np.testing.assert_array_equal(per_corner(mesh, "surfaceLabel", t), np.repeat(m.face_label, 3))
        np.testing.assert_array_equal(per_corner(mesh, "radiusNorm", t), m.radius_norm[corners])
        np.testing.assert_array_equal(per_corner(mesh, "ringPhase", t), m.ring_phase[corners])
        np.testing.assert_array_equal(per_corner(mesh, "heartwood", t), m.heartwood[corners])
        np.testing.assert_array_equal(per_corner(mesh, "crackSection", t), m.crack_section[corners])
        # face subsets partition the faces by surface label
        for sub_name, label in (("side", SIDE), ("endGrain", END), ("crack", CRACK)):
            sub = UsdGeom.Subset(stage.GetPrimAtPath(mesh.GetPath().AppendChild(sub_name)))
            assert sub.GetFamilyNameAttr().Get() == "surface"
            np.testing.assert_array_equal(np.asarray(sub.GetIndicesAttr().Get(t)),
                                          np.nonzero(m.face_label == label)[0])
    topo_attrs = (mesh.GetFaceVertexIndicesAttr(), mesh.GetFaceVertexCountsAttr())
    pv = UsdGeom.PrimvarsAPI(mesh)
    if seq.stable:
        # one topology: authored once, not per sample; so are the corner indices
        assert all(a.GetNumTimeSamples() == 0 for a in topo_attrs)
        for n in ("normals", "st", "displayColor"):
            assert pv.GetPrimvar(n).GetIndicesAttr().GetNumTimeSamples() == 0, n
    else:
        assert all(a.GetNumTimeSamples() == len(seq.meshes) for a in topo_attrs)
    for a in (mesh.GetPointsAttr(), mesh.GetExtentAttr(), pv.GetPrimvar("normals").GetAttr(),
              pv.GetPrimvar("displayColor").GetAttr()):
        assert len([t for t in a.GetTimeSamples() if t % fps == 0]) == len(seq.meshes), a.GetName()


@pytest.mark.parametrize("name", ["varying_usda", "stable_usda", "fps3_varying", "fps3_stable",
                                  "zup_cm", "payload"])
def test_closed_exact_and_consistent_at_every_time(out, name):
    """At the default time and every time sample of every attribute: the mesh is
    closed as authored, the extent is ComputeExtent's, and every primvar has
    the element count its interpolation needs against that time's points and faces."""
    p, seq, _, spec = out[name]
    stage = open_stage(p)
    mesh = mesh_of(stage)
    attrs = [a for a in mesh.GetPrim().GetAttributes() if a.HasAuthoredValue()]
    times = [Usd.TimeCode.Default()] + [Usd.TimeCode(t) for t in
                                        sorted({t for a in attrs for t in a.GetTimeSamples()})]
    for t in times:
        check_closed_exact(mesh, t)
        for pvn in ("normals", "st", "displayColor", "surfaceLabel", "radiusNorm", "ringPhase",
                    "heartwood", "crackSection"):
            per_corner(mesh, pvn, t)  # asserts the element count
    # the default time shows the last Section in the stable topology (like the
    # WoodgenAgingAPI attributes), the first (the earliest sample) in the varying one
    wv, _ = welded_points(seq.meshes[-1 if seq.stable else 0])
    s = 100.0 if spec.meters_per_unit == 0.01 else 1.0
    rot, _ = stage_frame(spec.up_axis, 1.0)
    np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get()), (wv @ rot.T) * s, atol=1e-4)


def test_stage_metadata_and_time_codes(out):
    p, seq, _, spec = out["varying_usda"]
    stage = open_stage(p)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    # the default frames_per_section: 12 frames (half a second at 24 fps) a Section
    fps = spec.frames_per_section
    assert fps == 12 == Spec().frames_per_section
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == fps * (N_SECTIONS - 1)
    assert stage.GetTimeCodesPerSecond() == 24 and stage.GetFramesPerSecond() == 24
    assert mesh_of(stage).GetPointsAttr().GetTimeSamples() == [fps * k for k in range(N_SECTIONS)]
    stage3 = open_stage(out["fps3_varying"][0])
    assert stage3.GetEndTimeCode() == 3 * (N_SECTIONS - 1)
    assert stage3.GetTimeCodesPerSecond() == 24 and stage3.GetFramesPerSecond() == 24


def test_frames_per_section_holds_varying_and_interpolates_stable(out):
    p, seq, _, _ = out["fps3_varying"]
    stage = open_stage(p)
    mesh = mesh_of(stage)
    pts = mesh.GetPointsAttr()
    # the point count changes every Section, so USD holds the points by itself;
    # the extent (which USD would blend) is also sampled at each Section's last
    # frame, so it stays the held points' exact bounds for the whole Section
    assert pts.GetTimeSamples() == [3.0 * k for k in range(N_SECTIONS)]
    assert mesh.GetExtentAttr().GetTimeSamples() == sorted(
        [3.0 * k for k in range(N_SECTIONS)] + [3.0 * k + 2 for k in range(N_SECTIONS - 1)])
    w1, _ = welded_points(seq.meshes[1])
    for t in (3.0, 4.0, 4.5, 5.0):
        np.testing.assert_allclose(np.asarray(pts.Get(Usd.TimeCode(t))), w1, atol=1e-6)
        check_closed_exact(mesh, Usd.TimeCode(t))
    p, seq, _, _ = out["fps3_stable"]
    stage = open_stage(p)
    pts = mesh_of(stage).GetPointsAttr()
    assert pts.GetTimeSamples() == [3.0 * k for k in range(N_SECTIONS)]
    mid = (welded_points(seq.meshes[1])[0] + welded_points(seq.meshes[2])[0]) / 2
    np.testing.assert_allclose(np.asarray(pts.Get(Usd.TimeCode(4.5))), mid, atol=1e-6)


def test_z_up_centimetres_baked_into_points(out):
    p, seq, _, spec = out["zup_cm"]
    stage = open_stage(p)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    mesh = mesh_of(stage)
    m = seq.meshes[-1]
    t = Usd.TimeCode(m.section * spec.frames_per_section)
    pts = np.asarray(mesh.GetPointsAttr().Get(t))
    wv, _ = welded_points(m)
    # builder +Y (up) becomes +Z, lengths in cm
    np.testing.assert_allclose(pts[:, 2], wv[:, 1] * 100, atol=1e-4)
    np.testing.assert_allclose(pts[:, 1], -wv[:, 2] * 100, atol=1e-4)
    np.testing.assert_allclose(pts[:, 0], wv[:, 0] * 100, atol=1e-4)
    nrm = per_corner(mesh, "normals", t)
    np.testing.assert_allclose(nrm[:, 2], m.normals[m.faces.ravel(), 1], atol=1e-6)
    # the log is 1 m long: 100 scene units along X
    ext = np.asarray(mesh.GetExtentAttr().Get(t))
    assert ext[1, 0] - ext[0, 0] == pytest.approx(100.0, rel=1e-6)
    rot, s = stage_frame("Z", 0.01)
    assert np.allclose(rot @ [0, 1, 0], [0, 0, 1]) and s == pytest.approx(100)
    # the rotation keeps handedness (determinant +1), so the winding stays outward
    assert np.linalg.det(rot) == pytest.approx(1.0)


def test_asset_structure(out):
    p, seq, result, spec = out["varying_usda"]
    stage = open_stage(p)
    root = stage.GetDefaultPrim()
    assert root and root.GetTypeName() == "Xform" and root.GetName() == "log"
    model = Usd.ModelAPI(root)
    assert model.GetKind() == "component"
    assert model.GetAssetIdentifier().path == "./log.usda"
    assert model.GetAssetName() == "log"
    assert model.GetAssetVersion().startswith(woodgen.__version__ + "+")
    assert stage.GetPrimAtPath("/log/geo").GetTypeName() == "Scope"
    assert stage.GetPrimAtPath("/log/mtl").GetTypeName() == "Scope"
    mesh = mesh_of(stage)
    assert mesh.GetSubdivisionSchemeAttr().Get() == "none"
    assert mesh.GetPrim().HasAPI(UsdShade.MaterialBindingAPI)
    material, _ = UsdShade.MaterialBindingAPI(mesh).ComputeBoundMaterial()
    assert material.GetPath() == Sdf.Path("/log/mtl/wood")
    surf = material.ComputeSurfaceSource()[0]
    assert surf.GetIdAttr().Get() == "UsdPreviewSurface"
    src = surf.GetInput("diffuseColor").GetConnectedSources()[0][0]
    reader = UsdShade.Shader(src.source.GetPrim())
    assert reader.GetIdAttr().Get() == "UsdPrimvarReader_float3"
    assert reader.GetInput("varname").Get() == "displayColor"
    assert surf.GetInput("metallic").Get() == 0.0
    pv = UsdGeom.PrimvarsAPI(mesh)
    names = ("normals", "displayColor", "st", "surfaceLabel", "radiusNorm", "ringPhase",
             "heartwood", "crackSection")
    interp = {n: pv.GetPrimvar(n).GetInterpolation() for n in names}
    # seams (labels, UVs, hard edges) live in faceVarying primvars; values that
    # every copy of a point shares are per point; per-face values are uniform
    assert interp == {"normals": "faceVarying", "displayColor": "faceVarying", "st": "faceVarying",
                      "surfaceLabel": "uniform", "radiusNorm": "vertex", "ringPhase": "vertex",
                      "heartwood": "vertex", "crackSection": "uniform"}
    # faceVarying primvars are indexed; the others where values repeat (distinct
    # values at most a quarter of the elements, over all Sections)
    fps = spec.frames_per_section
    for n in names:
        primvar = pv.GetPrimvar(n)
        if interp[n] == "faceVarying":
            assert primvar.IsIndexed(), n
            continue
        flat = [np.asarray(primvar.ComputeFlattened(Usd.TimeCode(m.section * fps))) for m in seq.meshes]
        distinct = sum(len(np.unique(f, axis=0)) for f in flat)
        assert primvar.IsIndexed() == (distinct <= 0.25 * sum(len(f) for f in flat)), n
    assert pv.GetPrimvar("surfaceLabel").IsIndexed() and pv.GetPrimvar("heartwood").IsIndexed()
    assert not mesh.GetNormalsAttr().HasAuthoredValue()
    # one material for the whole mesh; no subset carries a binding (Blender reads
    # subset bindings once, wrong at later frames of a varying topology)
    assert not UsdShade.MaterialBindingAPI(mesh).GetMaterialBindSubsets()
    for sub in UsdGeom.Subset.GetAllGeomSubsets(mesh):
        assert not sub.GetPrim().HasAPI(UsdShade.MaterialBindingAPI)
        assert not UsdShade.MaterialBindingAPI(sub.GetPrim()).GetDirectBindingRel()
    assert UsdGeom.Subset.GetFamilyType(mesh, "surface") == UsdGeom.Tokens.partition
    valid, why = UsdGeom.Subset.ValidateFamily(mesh, UsdGeom.Tokens.face, "surface")  # all times
    assert valid, why
    # extentsHint on the model root bounds every Section
    hint = np.asarray(UsdGeom.ModelAPI(root).GetExtentsHint(Usd.TimeCode.Default()))
    allv = np.concatenate([m.vertices for m in seq.meshes])
    np.testing.assert_allclose(hint, [allv.min(0), allv.max(0)], atol=1e-6)


def test_prim_names_from_file_names():
    from woodgen.export.usd import asset_prim_name

    assert asset_prim_name("/a/b/my log.v2.usda") == "my_log_v2"
    assert asset_prim_name("3logs.usdc") == "_3logs"
    assert payload_path("/x/y/log.v2.usda") == Path("/x/y/log.v2.payload.usdc")


def test_no_absolute_paths_or_times_in_output(out):
    for name in ("varying_usda", "payload"):
        p = out[name][0]
        text = p.read_text()
        assert str(p.parent) not in text and "/tmp" not in text
        assert "2026" not in text and "created" not in text.lower()
    with zipfile.ZipFile(out["usdz"][0]) as z:
        for info in z.infolist():
            assert info.date_time == (1980, 1, 1, 0, 0, 0)
            assert "/" not in info.filename


def test_colour_greys_over_time(out):
    p, seq, _, spec = out["stable_usda"]
    fps = spec.frames_per_section
    stage = open_stage(p)
    mesh = mesh_of(stage)
    # colours per face corner, labels per corner (the builder's split vertices)
    L, C = zip(*[mean_lightness_chroma(per_corner(mesh, "displayColor", Usd.TimeCode(m.section * fps)))
                 for m in seq.meshes])
    assert all(b < a for a, b in zip(L, L[1:])), L
    assert C[-1] < C[0] - 5, C
    # 2 years on a 0.3-year species: the side has greyed (weathered grey L* ~60) and
    # begun the later darkening (appearance model of ff56e5c: L* ~54 at 2 years)
    m = seq.meshes[-1]
    last = per_corner(mesh, "displayColor", Usd.TimeCode(m.section * fps))
    side = m.vertex_label[m.faces.ravel()] == SIDE
    Ls, Cs = mean_lightness_chroma(last[side])
    assert 45 < Ls < 62 and Cs < 10
    # the crack walls opened at Section CRACK_OPENS: fresh there, so brighter than the side
    crack = m.vertex_label[m.faces.ravel()] == CRACK
    at_open = per_corner(mesh, "displayColor", Usd.TimeCode(CRACK_OPENS * fps))
    Lc, _ = mean_lightness_chroma(at_open[crack])
    Lside, _ = mean_lightness_chroma(at_open[side])
    assert Lc > Lside + 10


def test_age_variants_give_static_meshes(out):
    p, seq, result, spec = out["varying_usda"]
    stage = open_stage(p)
    root = stage.GetDefaultPrim()
    vset = root.GetVariantSets().GetVariantSet("age")
    assert vset.GetVariantSelection() == ANIMATED_VARIANT
    names = vset.GetVariantNames()
    assert set(names) == {ANIMATED_VARIANT} | {variant_name(a) for a in AGES}
    times = np.array([m.time for m in seq.meshes])
    for age in AGES:
        vset.SetVariantSelection(variant_name(age))
        k = int(np.argmin(np.abs(times - age)))
        mesh = mesh_of(stage)
        pts = mesh.GetPointsAttr()
        assert pts.GetNumTimeSamples() == 0, "static variant must not be animated"
        wv, wf = welded_points(seq.meshes[k])
        np.testing.assert_allclose(np.asarray(pts.Get()), wv, atol=1e-6)
        np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()), wf.ravel())
        check_closed_exact(mesh, Usd.TimeCode.Default())
        # a static age is static at every time code
        np.testing.assert_allclose(np.asarray(pts.Get(Usd.TimeCode(5))), wv, atol=1e-6)
        assert root.GetAttribute("woodgen:ageYears").Get(Usd.TimeCode(0)) == pytest.approx(times[k])
        assert root.GetAttribute("woodgen:ageYears").GetNumTimeSamples() == 0
    vset.SetVariantSelection(ANIMATED_VARIANT)
    assert mesh_of(stage).GetPointsAttr().GetNumTimeSamples() == N_SECTIONS


def test_schema_applied_and_attributes(out):
    p, seq, result, spec = out["varying_usdc"]
    stage = open_stage(p)
    root = stage.GetDefaultPrim()
    assert root.HasAPI("WoodgenAgingAPI")
    assert root.GetAttribute("woodgen:species").Get() == spec.species
    assert root.GetAttribute("woodgen:seed").Get() == spec.seed
    assert root.GetAttribute("woodgen:generatorVersion").Get() == woodgen.__version__
    assert Spec.from_mapping(json.loads(root.GetAttribute("woodgen:config").Get())) == spec
    age = root.GetAttribute("woodgen:ageYears")
    fps = spec.frames_per_section
    assert age.GetTimeSamples() == [float(k * fps) for k in range(N_SECTIONS)]
    for s in result.states:
        t = Usd.TimeCode(s.index * fps)
        assert age.Get(t) == pytest.approx(s.time)
        assert root.GetAttribute("woodgen:moistureContent").Get(t) == pytest.approx(s.mc_mean)
        assert root.GetAttribute("woodgen:crackCount").Get(t) == len(s.cracks)
        widest = max((float(c.width.max()) for c in s.cracks), default=0.0)
        assert root.GetAttribute("woodgen:maxCrackWidth").Get(t) == pytest.approx(widest)
    # the default value is the final state, for readers that do not ask for a time
    assert age.Get() == pytest.approx(result.states[-1].time)


def test_attributes_readable_without_plugin(out):
    """A pxr without the woodgen plugin still reads every value (authored explicitly)."""
    p = out["varying_usdc"][0]
    code = (
        "import json, sys\n"
        "from pxr import Usd\n"
        "assert Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('WoodgenAgingAPI') is None\n"
        f"s = Usd.Stage.Open({str(p)!r})\n"
        "r = s.GetDefaultPrim()\n"
        "names = ['woodgen:species', 'woodgen:seed', 'woodgen:generatorVersion', 'woodgen:config',\n"
        "         'woodgen:ageYears', 'woodgen:moistureContent', 'woodgen:crackCount', 'woodgen:maxCrackWidth']\n"
        f"out = {{n: r.GetAttribute(n).Get(Usd.TimeCode({3 * out['varying_usdc'][3].frames_per_section})) "
        "for n in names}\n"
        "out['apiSchemas'] = list(r.GetPrimTypeInfo().GetAppliedAPISchemas())\n"
        "print(json.dumps(out))\n"
    )
    # a DCC without the plugin: no PXR_PLUGINPATH_NAME entry (import woodgen adds one,
    # which child processes inherit)
    env = {k: v for k, v in os.environ.items() if k != "PXR_PLUGINPATH_NAME"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/",
                         timeout=120, env=env)
    assert res.returncode == 0, res.stderr
    vals = json.loads(res.stdout)
    assert vals["apiSchemas"] == ["WoodgenAgingAPI"]
    assert vals["woodgen:species"] == "hinoki" and vals["woodgen:seed"] == 1
    assert vals["woodgen:ageYears"] == pytest.approx(3 * YEARS / (N_SECTIONS - 1))
    assert vals["woodgen:crackCount"] == 1
    assert all(vals[n] is not None for n in vals)


def test_payload_layout(out):
    p, seq, _, _ = out["payload"]
    pl = payload_path(p)
    assert pl.name == "pl.payload.usdc" and pl.exists()
    assert p.stat().st_size < pl.stat().st_size / 5  # the heavy data is in the payload
    unloaded = Usd.Stage.Open(str(p), Usd.Stage.LoadNone)
    root = unloaded.GetDefaultPrim()
    assert root.HasAuthoredPayloads() and Usd.ModelAPI(root).GetKind() == "component"
    assert not unloaded.GetPrimAtPath(root.GetPath().AppendChild("geo"))
    # the bounding box is known without loading the payload
    hint = np.asarray(UsdGeom.ModelAPI(root).GetExtentsHint(Usd.TimeCode.Default()))
    assert hint.shape == (2, 3) and np.all(hint[1] - hint[0] > 0.2)
    loaded = open_stage(p)
    mesh = mesh_of(loaded)
    assert mesh.GetPointsAttr().GetNumTimeSamples() == N_SECTIONS
    t = Usd.TimeCode((N_SECTIONS - 1) * out["payload"][3].frames_per_section)
    np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get(t)),
                               welded_points(seq.meshes[-1])[0], atol=1e-6)
    ref = root.GetPrimStack()[0].payloadList.GetAddedOrExplicitItems()[0]
    assert ref.assetPath == "./pl.payload.usdc"
    # the age variant is selectable from the entry file
    vset = loaded.GetDefaultPrim().GetVariantSets().GetVariantSet("age")
    vset.SetVariantSelection(variant_name(2.0))
    assert mesh_of(loaded).GetPointsAttr().GetNumTimeSamples() == 0


@pytest.mark.parametrize("name", ["usdz", "usdz_payload"])
def test_usdz_package(out, name):
    p, seq, _, _ = out[name]
    with zipfile.ZipFile(p) as z:
        infos = z.infolist()
        assert infos[0].filename == p.stem + ".usdc"
        assert len(infos) == (2 if name == "usdz_payload" else 1)
        raw = p.read_bytes()
        for info in infos:
            assert info.compress_type == zipfile.ZIP_STORED
            name_len = int.from_bytes(raw[info.header_offset + 26:info.header_offset + 28], "little")
            extra_len = int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
            assert (info.header_offset + 30 + name_len + extra_len) % 64 == 0
    stage = open_stage(p)
    assert mesh_of(stage).GetPointsAttr().GetNumTimeSamples() == N_SECTIONS


def test_usdz_archive_alignment_any_name_length(tmp_path):
    members = [("a" * n + ".usdc", bytes(range(7)) * n) for n in range(1, 6)]
    f = tmp_path / "x.usdz"
    write_usdz_archive(f, members)
    raw = f.read_bytes()
    with zipfile.ZipFile(f) as z:
        for (name, data), info in zip(members, z.infolist()):
            assert z.read(name) == data
            off = info.header_offset + 30 + len(name) + \
                int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
            assert off % 64 == 0


@pytest.mark.parametrize("ext,layout", [(".usda", "single"), (".usdc", "single"), (".usdz", "single"),
                                        (".usda", "payload"), (".usdz", "payload")])
def test_byte_identical(tmp_path, ext, layout):
    seq, result, spec = make("varying", layout=layout)
    hashes = []
    for sub in ("a", "b"):
        d = tmp_path / sub
        d.mkdir()
        usd.write(seq, spec, d / f"log{ext}", result=result)
        files = sorted(d.iterdir())
        hashes.append([(f.name, sha256_file(f)) for f in files])
    assert hashes[0] == hashes[1]


def test_byte_identical_across_processes(tmp_path, out):
    """A fresh interpreter writes the same bytes (no process-dependent state)."""
    p = out["varying_usdc"][0]
    target = tmp_path / p.name
    code = (
        "import sys; sys.path.insert(0, %r)\n"
        "from conftest_usd import synthetic_result, synthetic_sequence\n"
        "from woodgen import Spec\n"
        "from woodgen.export.usd import write\n"
        "seq = synthetic_sequence(%d, %r, topology='varying')\n"
        "spec = Spec(nodes=2000, sections=%d, years=%r, topology='varying', age_variants=%r, texture_size=256)\n"
        "write(seq, spec, %r, result=synthetic_result(spec, seq))\n"
    ) % (str(Path(__file__).parent), N_SECTIONS, YEARS, N_SECTIONS - 1, YEARS, AGES, str(target))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert sha256_file(target) == sha256_file(p)


def test_exporter_table_and_errors(tmp_path):
    from woodgen.export import usd

    for ext in (".usda", ".usdc", ".usd", ".usdz"):
        ex = exporter_for(tmp_path / f"x{ext}")
        assert ex.key == "usd" and ex.writer == usd.__name__ and ex.topology(None) is None
    seq, result, spec = make()
    with pytest.raises(WoodgenError):
        usd.write(seq, spec, tmp_path / "x.obj", result=result)
    with pytest.raises(WoodgenError):
        usd.write(seq, spec, tmp_path / "missing_dir" / "x.usda", result=result)
    # .usd is crate
    usd.write(seq, spec, tmp_path / "x.usd", result=result)
    assert (tmp_path / "x.usd").read_bytes()[:8] == b"PXR-USDC"
    # nothing but the output is left behind (atomic writes clean up)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["x.usd"]


@pytest.mark.parametrize("topology", ["varying", "stable"])
def test_static_asset_of_an_age(tmp_path, topology):
    """write(..., age=Y) (the CLI's --age): a static stage of the nearest Section,
    no time range and no time samples anywhere, closed and exact; byte-identical."""
    seq, result, spec = make(topology)
    times = np.array([m.time for m in seq.meshes])
    age = 1.1
    k = int(np.argmin(np.abs(times - age)))
    paths = []
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        p = tmp_path / sub / "static.usda"
        usd.write(seq, spec, p, result=result, age=age)
        paths.append(p)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    stage = open_stage(paths[0])
    assert not stage.HasAuthoredTimeCodeRange()
    root = stage.GetDefaultPrim()
    vset = root.GetVariantSets().GetVariantSet("age")
    assert vset.GetVariantSelection() == variant_name(age)
    assert ANIMATED_VARIANT not in vset.GetVariantNames()
    assert set(vset.GetVariantNames()) == {variant_name(age)} | {variant_name(a) for a in AGES}
    mesh = mesh_of(stage)
    for prim in Usd.PrimRange(root):
        for a in prim.GetAttributes():
            assert a.GetNumTimeSamples() == 0, a.GetPath()
    wv, wf = welded_points(seq.meshes[k])
    np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get()), wv, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()), wf.ravel())
    check_closed_exact(mesh, Usd.TimeCode.Default())
    assert root.GetAttribute("woodgen:ageYears").Get() == pytest.approx(times[k])
    # section=N names the variant by the Section
    usd.write(seq, spec, tmp_path / "sec.usdc", result=result, section=2)
    s2 = open_stage(tmp_path / "sec.usdc")
    assert s2.GetDefaultPrim().GetVariantSets().GetVariantSet("age").GetVariantSelection() == "section_2"
    np.testing.assert_allclose(np.asarray(mesh_of(s2).GetPointsAttr().Get()),
                               welded_points(seq.meshes[2])[0], atol=1e-6)
    with pytest.raises(WoodgenError, match="not both"):
        usd.write(seq, spec, tmp_path / "x.usda", result=result, section=1, age=1.0)
    with pytest.raises(WoodgenError, match="section 9"):
        usd.write(seq, spec, tmp_path / "x.usda", result=result, section=9)
