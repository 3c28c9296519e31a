"""End to end: a tiny real run (simulation -> mesh builder -> USD) read back with pxr
and passed through `woodgen validate`. One simulation (~3,000 nodes, 4 Sections)
shared by the module."""

from __future__ import annotations

import numpy as np
import pytest

import woodgen  # noqa: F401
from woodgen.export.texturing import atlas_layout
from woodgen import Spec
from woodgen.appearance.colour import mean_lightness_chroma
from woodgen.export import usd
from woodgen.export.usd import stage_frame, variant_name
from woodgen.mesh import CRACK, build_meshes
from woodgen.simulation.run import simulate
from woodgen.tools.validate import validate_file

from usd_mesh_checks import check_closed_exact, edge_report, per_corner, sample_times

from pxr import Usd, UsdGeom  # noqa: E402

AGES = (0.0, 1.0, 2.0)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    # debarked: the round trip's colour check is the bare wood's greying (under the
    # default log's bark the side stays covered); the default's USD round trip, in bark,
    # is tests/test_bark_default.py's test_usd_round_trip_of_the_default_log
    spec = Spec(nodes=3000, sections=4, years=2.0, segments=64, crack_detail=16, age_variants=AGES,
                texture_size=256, bark="off")
    result = simulate(spec)
    d = tmp_path_factory.mktemp("e2e")
    out = {}
    for topo in ("varying", "stable"):
        s = spec.replace(topology=topo)
        meshes = build_meshes(result, s, topology=topo)
        files = {}
        for name, kw in (("log.usdc", {}), ("log.usda", {}), ("log.usdz", {}),
                         ("pl.usda", {"layout": "payload"}),
                         ("zup.usdc", {"up_axis": "Z", "meters_per_unit": 0.01})):
            p = d / f"{topo}_{name}"
            usd.write(meshes, s.replace(**kw) if kw else s, p, result=result)
            files[name] = p
        out[topo] = (result, meshes, s, files)
    return out


def _mesh(stage):
    return UsdGeom.Mesh(stage.GetPrimAtPath(stage.GetDefaultPrim().GetPath().AppendPath("geo/log")))


@pytest.mark.slow
@pytest.mark.parametrize("topo", ["varying", "stable"])
def test_real_run_round_trip(run, topo):
    result, meshes, spec, files = run[topo]
    assert len(meshes.meshes) == len(result.states)
    stage = Usd.Stage.Open(str(files["log.usdc"]))
    mesh = _mesh(stage)
    fps = spec.frames_per_section
    samples = mesh.GetPointsAttr().GetTimeSamples()
    assert [t for t in samples if t % fps == 0] == [float(m.section * fps) for m in meshes.meshes]
    n = len(meshes.meshes)
    layout = atlas_layout([(k, 256) for k in range(n)])  # texture_size 256: every Section at 256
    for k, m in enumerate(meshes.meshes):
        t = Usd.TimeCode(m.section * fps)
        wv, wf = m.welded()
        np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get(t)), wv, atol=2e-7)
        np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get(t)), wf.ravel())
        labels = per_corner(mesh, "surfaceLabel", t)
        np.testing.assert_array_equal(labels, np.repeat(m.face_label, 3))
        # each Section's UV atlas in its own tile of the Section atlas
        np.testing.assert_allclose(per_corner(mesh, "st", t),
                                   layout.to_atlas(k, m.uv[m.faces.ravel()]), atol=1e-7)
        np.testing.assert_allclose(per_corner(mesh, "normals", t), m.normals[m.faces.ravel()], atol=1e-7)
    root = stage.GetDefaultPrim()
    for s in result.states:
        t = Usd.TimeCode(s.index * fps)
        assert root.GetAttribute("woodgen:crackCount").Get(t) == len(s.cracks)
        assert root.GetAttribute("woodgen:moistureContent").Get(t) == pytest.approx(s.mc_mean)
    if topo == "stable":
        assert mesh.GetFaceVertexIndicesAttr().GetNumTimeSamples() == 0
    # colour greys: mean L* and chroma of the side/end surface fall from felling to the end
    first, last = meshes.meshes[0], meshes.meshes[-1]
    c0 = per_corner(mesh, "displayColor", Usd.TimeCode(first.section * fps))
    c1 = per_corner(mesh, "displayColor", Usd.TimeCode(last.section * fps))
    L0, C0 = mean_lightness_chroma(c0[first.vertex_label[first.faces.ravel()] != CRACK])
    L1, C1 = mean_lightness_chroma(c1[last.vertex_label[last.faces.ravel()] != CRACK])
    assert L1 < L0 - 10 and C1 < C0 - 5


@pytest.mark.parametrize("topo", ["varying", "stable"])
def test_real_run_variants(run, topo):
    result, meshes, spec, files = run[topo]
    stage = Usd.Stage.Open(str(files["log.usda"]))
    vset = stage.GetDefaultPrim().GetVariantSets().GetVariantSet("age")
    times = np.array([m.time for m in meshes.meshes])
    for age in AGES:
        vset.SetVariantSelection(variant_name(age))
        m = meshes.meshes[int(np.argmin(np.abs(times - age)))]
        pts = _mesh(stage).GetPointsAttr()
        assert pts.GetNumTimeSamples() == 0
        np.testing.assert_allclose(np.asarray(pts.Get()), m.welded()[0], atol=2e-7)
        check_closed_exact(_mesh(stage), Usd.TimeCode.Default())


@pytest.mark.parametrize("topo", ["varying", "stable"])
@pytest.mark.parametrize("name", ["log.usdc", "log.usda", "log.usdz", "pl.usda", "zup.usdc"])
def test_real_run_validates(run, topo, name):
    assert validate_file(run[topo][3][name]) == []


@pytest.mark.parametrize("topo", ["varying", "stable"])
@pytest.mark.parametrize("name", ["log.usdc", "log.usda", "zup.usdc"])
def test_real_run_closed_and_exact_at_every_time(run, topo, name):
    """The mesh builder's real output, read back: at the default time and every
    sample the points are shared (one per topological vertex; positions repeat
    only where distinct vertices coincide in the builder's own welded mesh),
    every edge is in exactly two faces, consistently oriented, the extent is
    ComputeExtent's, normals and st are indexed faceVarying."""
    result, meshes, spec, files = run[topo]
    stage = Usd.Stage.Open(str(files[name]))
    mesh = _mesh(stage)
    by_time = {float(m.section * spec.frames_per_section): m for m in meshes.meshes}
    split_boundary = 0
    for t in sample_times(mesh):
        check_closed_exact(mesh, t)
        pts = np.asarray(mesh.GetPointsAttr().Get(t))
        # the default time: the last Section (stable), the first (varying: the earliest sample)
        m = meshes.meshes[-1 if meshes.stable else 0] if t.IsDefault() else by_time.get(t.GetValue())
        if m is None:  # a varying-mode hold sample: the Section before it
            m = max((v for k, v in by_time.items() if k < t.GetValue()), key=lambda v: v.section)
        wv, _ = m.welded()
        assert len(pts) == len(wv) < len(m.vertices)
        rot, scale = stage_frame(UsdGeom.GetStageUpAxis(stage), UsdGeom.GetStageMetersPerUnit(stage))
        expected = ((wv @ rot.T) * scale).astype(np.float32)
        np.testing.assert_array_equal(pts, expected)
        n_dup = len(pts) - len(np.unique(pts, axis=0))
        assert n_dup == len(expected) - len(np.unique(expected, axis=0))
        if topo == "varying":  # no closed crack walls: (nearly) every position once
            assert n_dup <= 0.005 * len(pts)
        # what the split points gave before: the seams were open
        split = edge_report(m.faces.ravel(), np.full(len(m.faces), 3))
        split_boundary = max(split_boundary, split["boundary"])
    assert split_boundary > 0
