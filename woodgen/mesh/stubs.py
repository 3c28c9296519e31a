"""Branch stubs: the stub of each cut or broken branch as a closed shell standing
proud of the log's side, labelled :data:`.labels.KNOT`.

:func:`woodgen.simulation.knots.branch_stubs` says which knots on the side keep
a stub, how long it stands proud and how jagged its end is. Each stub is the
branch's cylinder (radius: the knot's at the side) along the branch's axis (at
its insertion angle from the log's axis, outward and up the stem), built as its
own closed shell (every edge shared by two of its faces) appended to the log's
mesh after the wood and the bark, as the bark's pieces are
(:mod:`.bark`), so the boolean, the end caps and the stable topology's lattice
map never see it:

* **foot**: a ring :data:`INSET` below the wood surface, closed by a hidden fan
  (the stub meets the side without a gap wherever the outline lies);
* a **sound** (limbed) stub is cut near flush with the side: its end a plane
  parallel to it;
* a **dead** stub has a collar, a ring just above the surface :data:`COLLAR`
  wider than the knot (the bark and wood swelling round a dead branch's base),
  a middle ring, and is broken across
  the branch, its end ring jagged (seeded heights round it, up to
  :data:`JAG` of the radius times the stub's ``jag``) and its centre splintered
  proud or sunk, tapering to :data:`TAPER` of its radius (weathered);
* **end**: a fan over the end ring.

Points are given as (u, h, x) like the bark's (:func:`woodgen.mesh.bark.place`):
u the side's arc fraction, h the offset along the ray from the pith off the
wood's outline at this Section, x along the log in the straight frame; then
through the stem form's map like every vertex. A branch leaves the side at the
knot's oval (``phi``, ``z``); its axis runs at ``angle`` to the log's axis, so
a point at distance s along it and (c, e) across it (c round the log, e in the
plane of the axis and the radius) has h = s sin a + e cos a and x = x0 + s cos a
- e sin a; c is turned into arc fraction at the point's own radius (the side's
rays spread). With bark the stub is longer by the bark's thickness (it stands
proud of the bark by its length).

UVs: the stubs' own atlas island (``('stub',)``, metres): each stub's wall
unrolled (round it x along it), its end cap beside it; the bake draws them as the
knot's wood (``meta['stub_sx']``: the side's (arc fraction, axial position) each
stub vertex takes its texture from: the end cap shows the knot's oval with its
rings, the end grain of the branch; the walls its rim, the branch's side
grain, dark bark on a dead one), greying with the side.

Cost: :data:`SEGMENTS` points round, 2 x SEGMENTS triangles a ring gap and
SEGMENTS for each fan: 40 triangles for a sound stub (two rings), 80 for a
dead one (four).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Points round a stub.
SEGMENTS = 10
#: Depth of a stub's foot below the wood surface, m.
INSET = 0.002
#: Height of the collar ring above the wood (or bark) surface, m.
COLLAR_HEIGHT = 0.002
#: A dead stub's collar radius over the knot's (the swelling round a dead branch).
COLLAR = 1.15
#: A broken stub's end jag, over its radius (heights round the end ring).
JAG = 0.45
#: A dead stub's radius at its end over its foot's (weathered, tapered).
TAPER = 0.8


@dataclass
class StubGeometry:
    """Per vertex of the stubs' part of a mesh: the parameters that place it at
    any Section (:func:`place`), its raw UV, its texture point on the side and
    its topological vertex."""

    u: np.ndarray  # (V,) arc fraction on the outline
    h: np.ndarray  # (V,) offset along the ray from the pith off the outline, m
    x: np.ndarray  # (V,) along the log (straight frame), m
    faces: np.ndarray  # (F, 3) local (wound outwards by :func:`orient` once placed)
    uv: np.ndarray  # (V, 2) raw UV of the ('stub',) island, m
    sx: np.ndarray  # (V, 2) (arc fraction, axial position m) of the side point whose knot texture it takes
    weld: np.ndarray  # (V,) local topological vertex id
    stub: np.ndarray  # (V,) index of the stub


def _arc_of_angle(lattice, angle_of):
    """(phi table, u table): the side's rest arc fraction as a function of the
    ring-coordinate angle, from the lattice's boundary nodes."""
    from ..simulation.bark import rest_arc

    b = np.asarray(lattice.boundary)
    rest_u = rest_arc(lattice)
    phi = np.unwrap(angle_of(np.asarray(lattice.positions, float)[b]))
    return phi, rest_u


def build(stubs: list, lattice, angle_of, length: float, perimeter: float, radius: float,
          bark_thickness: float = 0.0, seed: int = 0) -> StubGeometry | None:
    """The stubs' shells (module docstring), or None when there are none.

    ``stubs``: :func:`woodgen.simulation.knots.branch_stubs`. ``angle_of``: (N, 2)
    section points -> ring-coordinate angles. ``length``, ``perimeter``,
    ``radius``: the log's (m). ``bark_thickness``: m of bark the stubs go
    through (0 on a debarked log). Stubs whose footprint would cross an end of
    the log or the side's seam (u = 0/1), or an earlier stub's, are left out."""
    if not stubs:
        return None
    phi_tab, u_tab = _arc_of_angle(lattice, angle_of)
    L = float(length)
    n = SEGMENTS
    th = 2 * np.pi * np.arange(n) / n
    U, H, X, F, UV, SX, W, S = [], [], [], [], [], [], [], []
    nv = nw = 0
    u_off = 0.0
    boxes = []
    for k, st in enumerate(stubs):
        a = float(np.clip(st["angle"], np.radians(20), np.radians(90)))
        rad = float(st["half_t"])
        x0 = float(st["z"]) - 0.5 * L
        dead = bool(st["dead"])
        sa, ca = np.sin(a), np.cos(a)
        collar_h = bark_thickness + COLLAR_HEIGHT
        top = float(st["length"]) + bark_thickness  # height of the end above the wood
        if dead:  # a broken end across the branch needs the height its slant and jag take
            top = max(top, collar_h + 0.003 + TAPER * rad * ca + JAG * rad * sa)
        else:
            top = max(top, bark_thickness + 0.001)
        reach = COLLAR * rad / sa + top / np.tan(a) + 2.0 * rad
        if not (-0.5 * L + reach < x0 < 0.5 * L - reach):
            continue
        p0 = float(st["phi"])
        p0 = p0 + 2 * np.pi * np.round((phi_tab[0] - p0) / (2 * np.pi))
        while p0 < phi_tab[0]:
            p0 += 2 * np.pi
        u0 = float(np.interp(p0, phi_tab, u_tab))
        du = COLLAR * rad / perimeter * 1.5
        if not (du < u0 < 1.0 - du):
            continue
        # a stub whose box on the side (round x along, m; with its lean up the stem)
        # meets an earlier one's is left out: branches of a whorl side by side
        box = (u0 * perimeter, x0 + 0.5 * top / np.tan(a), 1.1 * COLLAR * rad + 0.001,
               COLLAR * rad / sa + 0.5 * top / np.tan(a) + 0.001)
        if any(abs(box[0] - b[0]) < box[2] + b[2] and abs(box[1] - b[1]) < box[3] + b[3] for b in boxes):
            continue
        boxes.append(box)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5355, int(st["knot"])]))
        # rings: (radius factor, height of the ring's h = const plane; the broken end's on its axis)
        if dead:
            low_end = top - TAPER * rad * ca - JAG * rad * sa
            rings = [(COLLAR, -INSET), (COLLAR, collar_h), (0.5 * (1.0 + TAPER), 0.5 * (collar_h + low_end)),
                     (TAPER, top)]
        else:
            rings = [(1.0, -INSET), (1.0, top)]
        # ring points: on the plane h = const through the branch's cylinder (an oval:
        # rad across, rad / sin a along; the point at angle th is (c, e) = r (cos th,
        # -sin th) across the axis); the broken end: across the axis, jagged
        c = np.cos(th)
        e_dir = np.sin(th)
        pts = []
        jag = JAG * float(st["jag"]) * rng.uniform(-1.0, 1.0, n) if dead else np.zeros(n)
        jag = np.clip(0.6 * jag + 0.4 * np.roll(jag, 1), -JAG, JAG)
        for i, (f, hh) in enumerate(rings):
            r = rad * f
            if dead and i == len(rings) - 1:
                s_ = hh / sa + jag * rad
                h = s_ * sa - r * e_dir * ca
                x = x0 + s_ * ca + r * e_dir * sa
            else:
                h = np.full(n, hh)
                x = x0 + h / np.tan(a) + r * e_dir / sa
            pts.append((r * c, h, x))
        tip_s = top / sa
        centre_h = tip_s * sa + (rng.uniform(-0.3, 0.6) * JAG * float(st["jag"]) * rad * sa if dead else 0.0)
        centre_x = x0 + centre_h / np.tan(a)
        # vertices: wall rings with a seam copy (n + 1 each), then the foot fan and end fan
        nr = len(rings)
        wall_c = np.concatenate([np.append(p[0], p[0][0]) for p in pts])
        wall_h = np.concatenate([np.append(p[1], p[1][0]) for p in pts])
        wall_x = np.concatenate([np.append(p[2], p[2][0]) for p in pts])
        ring_w = np.arange(nr)[:, None] * n + np.append(np.arange(n), 0)[None, :]  # weld of wall vertices
        # raw UV of the wall: round it (m) x along it (m, the rings' mean spacing)
        circ = 2 * np.pi * rad
        along = np.concatenate([[0.0], np.cumsum([np.mean(np.hypot(pts[i + 1][1] - pts[i][1], pts[i + 1][2] - pts[i][2]))
                                                 for i in range(nr - 1)])])
        wall_uv = np.stack([u_off + np.tile(np.append(th, 2 * np.pi) / (2 * np.pi) * circ, nr),
                            np.repeat(along, n + 1)], 1)
        nwall = nr * (n + 1)
        # foot fan (hidden) and end fan: copies of the first and last ring, and a centre each
        foot_c, foot_h, foot_x = pts[0]
        end_c, end_h, end_x = pts[-1]
        cu = u_off + circ + 1.2 * rad * COLLAR  # the end cap beside the wall in the island
        cap_uv = np.stack([cu + end_c, along[-1] * 0.5 + (end_x - end_x.mean()) * sa + 0.0 * end_h], 1)
        # the hidden foot: a speck above the end cap (no texel of another face)
        fv = along[-1] * 0.5 + 1.5 * COLLAR * rad
        foot_uv = np.stack([cu + 0.05 * foot_c, fv + 0.05 * (foot_x - foot_x.mean())], 1)
        cc = np.concatenate([wall_c, foot_c, [0.0], end_c, [0.0]])
        hh = np.concatenate([wall_h, foot_h, [-INSET], end_h, [centre_h]])
        xx = np.concatenate([wall_x, foot_x, [x0 - INSET / np.tan(a)], end_x, [centre_x]])
        uv = np.concatenate([wall_uv, foot_uv, [[cu, fv]], cap_uv, [[cu, along[-1] * 0.5]]])
        weld = np.concatenate([ring_w.ravel(), np.arange(n), [nr * n], (nr - 1) * n + np.arange(n), [nr * n + 1]])
        # faces (local): wall quads, foot fan (facing the wood), end fan (outwards)
        f = []
        for i in range(nr - 1):
            a0 = i * (n + 1) + np.arange(n)
            b0 = (i + 1) * (n + 1) + np.arange(n)
            f += [np.stack([a0, a0 + 1, b0 + 1], 1), np.stack([a0, b0 + 1, b0], 1)]
        fo = nwall + np.arange(n)
        fc = nwall + n
        f.append(np.stack([np.full(n, fc), fo[(np.arange(n) + 1) % n], fo], 1))
        eo = nwall + n + 1 + np.arange(n)
        ec = nwall + 2 * n + 1
        f.append(np.stack([np.full(n, ec), eo, eo[(np.arange(n) + 1) % n]], 1))
        f = np.concatenate(f)
        # arc fraction at the point's own radius (the side's rays spread outwards)
        u = u0 + cc / (perimeter * (1.0 + np.maximum(hh, 0.0) / max(radius, 1e-9)))
        # texture point on the side: the end cap and the end fan's centre map into
        # the oval (the branch's end grain), the walls onto its rim
        rho = np.concatenate([np.full(nwall, 0.96), np.full(n + 1, 0.5), 0.9 * np.append(np.ones(n), 0.0)])
        ang = np.concatenate([np.tile(np.append(th, 0.0), nr), th, [0.0], th, [0.0]])
        sx = np.stack([u0 + rho * np.cos(ang) * rad / perimeter,
                       x0 + rho * np.sin(ang) * st["half_z"]], 1)
        U.append(u); H.append(hh); X.append(xx); F.append(f + nv); UV.append(uv); SX.append(sx)
        W.append(weld + nw); S.append(np.full(len(u), k, np.int64))
        nv += len(u)
        nw += nr * n + 2
        u_off = cu + 1.5 * rad * COLLAR
    if not U:
        return None
    return StubGeometry(u=np.concatenate(U), h=np.concatenate(H), x=np.concatenate(X),
                        faces=np.concatenate(F).astype(np.int64), uv=np.concatenate(UV),
                        sx=np.concatenate(SX), weld=np.concatenate(W).astype(np.int64),
                        stub=np.concatenate(S))


def place(geom: StubGeometry, lattice, positions, pith) -> tuple[np.ndarray, np.ndarray]:
    """(plane points (V, 2), axial positions (V,)) of the stubs' vertices at node
    ``positions`` (straight frame, before the stem form): the outline point at
    arc fraction u, moved h along the ray from the pith."""
    from ..simulation.bark import rest_arc

    b = np.asarray(lattice.boundary)
    rest_u = rest_arc(lattice)
    cur = np.asarray(positions, float)[b]
    nb = len(b)
    uu = np.mod(geom.u, 1.0)
    i = np.clip(np.searchsorted(rest_u, uu, side="right") - 1, 0, nb - 1)
    u_next = np.where(i + 1 < nb, rest_u[np.minimum(i + 1, nb - 1)], 1.0)
    f = np.clip((uu - rest_u[i]) / np.maximum(u_next - rest_u[i], 1e-15), 0.0, 1.0)
    p = cur[i] * (1.0 - f)[:, None] + cur[(i + 1) % nb] * f[:, None]
    r = p - np.asarray(pith, float)
    r /= np.maximum(np.hypot(r[:, 0], r[:, 1]), 1e-12)[:, None]
    return p + geom.h[:, None] * r, geom.x.copy()


def orient(verts3: np.ndarray, faces: np.ndarray, stub_of_vertex: np.ndarray) -> np.ndarray:
    """``faces`` (local) with each stub's shell wound outwards (flipped where its
    signed volume at ``verts3`` is negative)."""
    if len(faces) == 0:
        return faces
    a, b, c = verts3[faces[:, 0]], verts3[faces[:, 1]], verts3[faces[:, 2]]
    vol = np.einsum("ij,ij->i", a - a.mean(0), np.cross(b - a.mean(0), c - a.mean(0)))
    k = stub_of_vertex[faces[:, 0]]
    per = np.bincount(k, weights=vol, minlength=int(k.max()) + 1)
    flip = per[k] < 0
    out = faces.copy()
    out[flip] = out[flip][:, [0, 2, 1]]
    return out


def stub_faces(mesh) -> np.ndarray:
    """(F,) bool: the faces of a mesh's branch stubs (its ``('stub',)`` island)."""
    from .uvatlas import STUB_ISLAND

    isl = mesh.meta.get("island_label")
    if isl is None:
        return np.zeros(len(mesh.faces), bool)
    return np.asarray(isl)[np.asarray(mesh.faces)[:, 0]] == STUB_ISLAND
