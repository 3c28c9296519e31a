"""The mesh stage's frame and geometry: cross-section plane to 3D coordinates and back,
outline resampling, polygon area, enclosed volume and vertex normals.

Frame: metres, +Y up, the log's axis along +X, centred on the origin. A point
``(u, v)`` of the 2D cross-section at axial position ``x`` maps to
``(X, Y, Z) = (x, v, -u)`` (:data:`PLANE_TO_3D`, a proper rotation of the
right-handed frame ``(u, v, x)``), so a counter-clockwise outline extruded
along +X gives outward normals. Faces are counter-clockwise seen from outside.
"""

from __future__ import annotations

import numpy as np

#: (X, Y, Z) = PLANE_TO_3D @ (u, v, x): plane coordinates (u, v) and axial
#: position x to the 3D frame (log axis +X, +Y up). det = +1 (right-handed).
PLANE_TO_3D = np.array([[0.0, 0.0, 1.0],
                        [0.0, 1.0, 0.0],
                        [-1.0, 0.0, 0.0]])


def to_3d(uv: np.ndarray, x: np.ndarray | float) -> np.ndarray:
    """Plane points (n, 2) at axial position(s) x -> 3D points (n, 3)."""
    uv = np.asarray(uv, float)
    x = np.broadcast_to(np.asarray(x, float), (len(uv),))
    return np.stack([x, uv[:, 1], -uv[:, 0]], axis=1)


def to_plane(p3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """3D points (n, 3) -> (plane points (n, 2), axial positions (n,))."""
    p3 = np.asarray(p3, float)
    return np.stack([-p3[:, 2], p3[:, 1]], axis=1), p3[:, 0].copy()


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _polygon_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def resample_outline(points: np.ndarray, n: int) -> np.ndarray:
    """Resample a closed polygon (B, 2) to n points evenly spaced by arc length,
    starting at its first point; returns (n, 2), counter-clockwise."""
    p = np.asarray(points, float)
    if _polygon_area(p) < 0:
        p = p[::-1]
    closed = np.vstack([p, p[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(n) * (cum[-1] / n)
    return np.stack([np.interp(t, cum, closed[:, 0]), np.interp(t, cum, closed[:, 1])], axis=1)


def _vertex_normals(verts: np.ndarray, faces: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3) float32; vertices whose faces all
    have zero area take ``fallback`` (or +X)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    fn = np.cross(b - a, c - a)
    n = np.zeros_like(verts)
    for k in range(3):
        for d in range(3):
            n[:, d] += np.bincount(faces[:, k], weights=fn[:, d], minlength=len(verts))
    ln = np.linalg.norm(n, axis=1)
    bad = ln <= 1e-30
    n[~bad] /= ln[~bad, None]
    if bad.any():
        n[bad] = fallback[bad] if fallback is not None else np.array([1.0, 0.0, 0.0])
    return n.astype(np.float32)
