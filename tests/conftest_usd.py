"""Synthetic inputs for the USD/validate/appearance tests: a shrinking, cracking
cylinder standing in for the mesh builder's output, and a minimal simulation
result carrying what the exporters read (times, moisture, cracks, spec).

The meshes follow the :class:`woodgen.mesh.SectionMesh` contract: metres, +Y up,
axis along X, outward counter-clockwise faces, vertices split where the label
changes, every per-vertex field filled.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import trimesh

from woodgen.mesh import CRACK, END, SIDE, MeshSequence, SectionMesh
from woodgen.simulation.states import Crack, SectionState

RADIUS, LENGTH = 0.15, 1.0
#: Section in which the fake crack opens.
CRACK_OPENS = 2
N_RINGS = 12


def cylinder_mesh(section: int, time: float, segments: int, radius: float,
                  crack_open: bool) -> SectionMesh:
    """A closed cylinder along X split into side / end / (fake) crack vertices."""
    cyl = trimesh.creation.cylinder(radius=radius, height=LENGTH, sections=segments)
    # trimesh's cylinder runs along Z: turn it so the axis is X (z -> x, x -> y, y -> z).
    v0 = cyl.vertices[:, [2, 0, 1]]
    f0 = np.asarray(cyl.faces, dtype=np.int64)
    fn = np.cross(v0[f0[:, 1]] - v0[f0[:, 0]], v0[f0[:, 2]] - v0[f0[:, 0]])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    flabel = np.where(np.abs(fn[:, 0]) > 0.99, END, SIDE).astype(np.uint8)
    if crack_open:
        # A few side faces near the top play the crack interior.
        ang = np.arctan2(v0[f0].mean(axis=1)[:, 2], v0[f0].mean(axis=1)[:, 1])
        side = np.nonzero(flabel == SIDE)[0]
        pick = side[np.argsort(np.abs(ang[side] - np.pi / 2), kind="stable")[:4]]
        flabel[pick] = CRACK
    # split vertices per (label, original vertex): one label and one normal per vertex
    key = flabel[:, None].astype(np.int64) * len(v0) + f0
    uniq, inv = np.unique(key.reshape(-1), return_inverse=True)
    faces = inv.reshape(-1, 3).astype(np.int32)
    vid = uniq % len(v0)
    vlabel = (uniq // len(v0)).astype(np.uint8)
    verts = v0[vid]
    normals = np.zeros_like(verts)
    r = np.hypot(verts[:, 1], verts[:, 2])
    side_v = vlabel != END
    normals[side_v, 1:] = verts[side_v, 1:] / r[side_v, None]
    normals[~side_v, 0] = np.sign(verts[~side_v, 0])
    uv = np.where(side_v[:, None],
                  np.stack([(np.arctan2(verts[:, 2], verts[:, 1]) / (2 * np.pi)) % 1.0,
                            verts[:, 0] + LENGTH / 2], axis=1),
                  np.stack([verts[:, 1] / (2 * radius) + 0.5, verts[:, 2] / (2 * radius) + 0.5], axis=1))
    rn = np.clip(r / radius, 0, 1)
    return SectionMesh(
        section=section, time=time, vertices=verts.astype(np.float64), faces=faces,
        normals=normals.astype(np.float32), uv=uv.astype(np.float32), face_label=flabel,
        vertex_label=vlabel, radius_norm=rn.astype(np.float32),
        ring_phase=((rn * N_RINGS) % 1.0).astype(np.float32),
        heartwood=(rn < 0.65).astype(np.float32),
        crack_section=np.where(vlabel == CRACK, CRACK_OPENS, -1).astype(np.int32))


def synthetic_sequence(n_sections: int = 4, years: float = 2.0, topology: str = "varying",
                       segments: int = 24) -> MeshSequence:
    """Meshes of a log that shrinks 1 % per Section; varying mode adds outline
    segments each Section (changing topology), stable mode keeps one topology."""
    times = np.linspace(0.0, years, n_sections)
    meshes = []
    for k, t in enumerate(times):
        seg = segments + (4 * k if topology == "varying" else 0)
        crack = k >= CRACK_OPENS if topology == "varying" else True
        meshes.append(cylinder_mesh(k, float(t), seg, RADIUS * (1 - 0.01 * k), crack))
    return MeshSequence(meshes=meshes, topology=topology, times=times)


def synthetic_result(spec, meshes: MeshSequence):
    """A stand-in SimulationResult: states with time, moisture and cracks."""
    states = []
    for k, t in enumerate(meshes.times):
        cracks = []
        if k >= CRACK_OPENS:
            w = np.array([1e-3 * (k - CRACK_OPENS + 1), 5e-4, 0.0])
            cracks.append(Crack(id=0, kind="radial_check", springs=np.array([1, 2], np.int32),
                                polyline=np.array([[0, 0.15], [0, 0.1], [0, 0.05]]), width=w,
                                length=0.1, depth=0.1, opened_section=CRACK_OPENS,
                                reaches_surface=True))
        states.append(SectionState(
            index=k, time=float(t), positions=np.zeros((3, 2)), broken=np.zeros(2, bool),
            opening=np.zeros(2), moisture=None, mc_mean=0.6 - 0.1 * k, mc_surface=0.3,
            mc_core=0.8, energy=0.0, residual=0.0, n_solves=1, n_breaks=0, cracks=cracks))
    return SimpleNamespace(spec=spec, states=states, lattice=None,
                           break_section=np.zeros(0, np.int32), tolerance=1e-6)
