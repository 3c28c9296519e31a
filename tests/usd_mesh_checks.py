"""Checks of woodgen's USD mesh read back with pxr, shared by the USD tests:
one value per face corner whatever a primvar's interpolation, the closed
surface (every edge in exactly two faces, consistently oriented) and the exact
extent."""

from __future__ import annotations

import numpy as np

from pxr import Usd, UsdGeom  # noqa: E402


def per_corner(mesh, name: str, t) -> np.ndarray:
    """Primvar ``name`` at time ``t``, one value per face corner (faceVertexIndices order)."""
    pv = UsdGeom.PrimvarsAPI(mesh).GetPrimvar(name)
    flat = np.asarray(pv.ComputeFlattened(t))
    interp = pv.GetInterpolation()
    idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(t))
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(t))
    if interp == "faceVarying":
        assert len(flat) == len(idx), name
        return flat
    if interp in ("vertex", "varying"):
        assert len(flat) == len(np.asarray(mesh.GetPointsAttr().Get(t))), name
        return flat[idx]
    if interp == "uniform":
        assert len(flat) == len(counts), name
        return np.repeat(flat, counts, axis=0)
    raise AssertionError(f"{name}: unexpected interpolation {interp}")


def edge_report(face_vertex_indices, counts) -> dict:
    """Counts of boundary (1 face), non-manifold (> 2 faces) and mis-oriented
    (a directed edge used twice) edges of a polygon mesh."""
    idx = np.asarray(face_vertex_indices, np.int64)
    counts = np.asarray(counts, np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    nxt = np.arange(len(idx)) + 1
    ends = starts + counts
    face_of = np.repeat(np.arange(len(counts)), counts)
    nxt = np.where(nxt == ends[face_of], starts[face_of], nxt)
    directed = np.stack([idx, idx[nxt]], axis=1)
    und = np.sort(directed, axis=1)
    _, c_und = np.unique(und, axis=0, return_counts=True)
    _, c_dir = np.unique(directed, axis=0, return_counts=True)
    return {"boundary": int((c_und == 1).sum()), "non_manifold": int((c_und > 2).sum()),
            "misoriented": int((c_dir > 1).sum()), "edges": int(len(c_und))}


def sample_times(mesh) -> list:
    """The default time and every authored time sample of the mesh's points."""
    return [Usd.TimeCode.Default()] + [Usd.TimeCode(t) for t in mesh.GetPointsAttr().GetTimeSamples()]


def check_closed_exact(mesh, t) -> dict:
    """Assert the mesh at ``t`` is closed and consistently oriented as authored,
    that its extent is exactly ComputeExtent's and that normals and st are
    indexed faceVarying; return the edge report."""
    pts = np.asarray(mesh.GetPointsAttr().Get(t))
    idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(t))
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(t))
    assert len(pts) and len(idx) == counts.sum()
    rep = edge_report(idx, counts)
    assert rep["boundary"] == rep["non_manifold"] == rep["misoriented"] == 0, (t, rep)
    # every point is used
    assert len(np.unique(idx)) == len(pts), t
    ext = np.asarray(mesh.GetExtentAttr().Get(t))
    computed = np.asarray(UsdGeom.Boundable.ComputeExtentFromPlugins(mesh, t))
    np.testing.assert_array_equal(ext, computed)
    np.testing.assert_array_equal(ext, [pts.min(0), pts.max(0)])
    pv = UsdGeom.PrimvarsAPI(mesh)
    for name in ("normals", "st"):
        p = pv.GetPrimvar(name)
        assert p.GetInterpolation() == "faceVarying" and p.IsIndexed(), name
        assert len(p.GetIndices(t)) == len(idx), name
        assert np.asarray(p.GetIndices(t)).max() < len(p.Get(t)), name
    assert not mesh.GetNormalsAttr().HasAuthoredValue()  # primvars:normals only
    return rep
