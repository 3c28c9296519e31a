"""A synthetic simulation for the mesh stage's tests and benchmarks.

:func:`synthetic_result` builds a :class:`~woodgen.simulation.states.SimulationResult`
of known geometry (the real lattice, uniform shrinkage, hand-made radial checks)
without running the simulation. Import it as ``from synthetic_simulation import
synthetic_result`` (pytest puts ``tests/`` on the path; the benchmarks add it).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from woodgen.mesh.sampling import _pith_node
from woodgen.simulation.lattice import lattice_for
from woodgen.simulation.states import Crack, SectionState, SimulationResult


def synthetic_result(spec, n_cracks: int = 4, shrink: float = 0.03, max_width: float = 3e-3,
                     seed: int | None = None):
    """A hand-made :class:`~woodgen.simulation.states.SimulationResult` with radial checks.

    The lattice is the real one (``lattice_for(spec)``); Section k's node
    positions are the green ones shrunk uniformly about the origin by
    ``shrink * k / (S - 1)``; ``n_cracks`` radial checks run from the bark inward
    (depth 10-50 % of the radius), open at different Sections and widen linearly
    afterwards, their width falling from ``max_width`` (scaled per crack) at the
    mouth to 0 at the tip. Springs within half a cell of a crack's line are marked
    broken from its opening Section, with the crack's width as their opening.
    This is a geometric fixture, not physics: use :func:`woodgen.simulate` for that.
    """
    lat = lattice_for(spec)
    S = int(spec.sections) + 1
    rng = np.random.default_rng([int(spec.seed if seed is None else seed), 0xC4AC])
    h = float(lat.meta["spacing"])
    pith = lat.positions[_pith_node(lat)]
    lines, opened, wscale = _synthetic_lines(lat, rng, n_cracks, S, h, pith)
    springs_of, sfrac = _springs_along(lat, lines, h, pith)
    break_section = np.full(lat.n_springs, -1, np.int64)
    for i, sp in enumerate(springs_of):
        fresh = sp[break_section[sp] < 0]
        break_section[fresh] = opened[i]
    states = [_synthetic_state(k, S, lat, spec, shrink, max_width, n_cracks, opened, wscale,
                               lines, springs_of, sfrac, break_section)
              for k in range(S)]
    return SimulationResult(spec=spec, lattice=lat, states=states,
                            break_section=break_section.astype(np.int32), tolerance=1e-6)


def _synthetic_lines(lat, rng, n_cracks: int, S: int, h: float, pith: np.ndarray):
    """The fixture's crack lines from the bark inward, their opening Sections and
    width scales (the random draws in their fixed order)."""
    R = lat.outer_radius
    bnd = lat.positions[lat.boundary]
    ang_b = np.arctan2(bnd[:, 1] - pith[1], bnd[:, 0] - pith[0])
    rad_b = np.hypot(bnd[:, 0] - pith[0], bnd[:, 1] - pith[1])
    o = np.argsort(ang_b)
    ang_b, rad_b = ang_b[o], rad_b[o]
    angles = np.sort(rng.uniform(0, 2 * np.pi, n_cracks)) if n_cracks else np.zeros(0)
    # keep checks apart so they do not overlap (a fixture, not a fracture model)
    if n_cracks > 1:
        angles = np.linspace(0, 2 * np.pi, n_cracks, endpoint=False) + rng.uniform(-0.3, 0.3, n_cracks) * (2 * np.pi / n_cracks)
    depth = rng.uniform(0.1, 0.5, n_cracks) * R
    opened = rng.integers(1, max(2, S), n_cracks) if S > 1 else np.zeros(n_cracks, int)
    wscale = rng.uniform(0.4, 1.0, n_cracks)
    lines = []
    for a, d in zip(angles, depth):
        r0 = float(np.interp(a, ang_b, rad_b, period=2 * np.pi))
        m = max(3, int(np.ceil(d / h)) + 1)
        rr = np.linspace(r0, r0 - d, m)
        lines.append(pith + rr[:, None] * np.array([np.cos(a), np.sin(a)]))
    return lines, opened, wscale


def _springs_along(lat, lines: list, h: float, pith: np.ndarray):
    """Per line: the springs within half a cell of it (mouth first) and their
    fraction of the way from the mouth to the tip."""
    mids0 = lat.spring_midpoints()
    springs_of, sfrac = [], []
    tree = cKDTree(mids0)
    for line in lines:
        seg = np.hypot(*np.diff(line, axis=0).T)
        cum = np.concatenate([[0], np.cumsum(seg)])
        dense = np.linspace(0, cum[-1], max(4, int(cum[-1] / (0.25 * h))))
        pts = np.stack([np.interp(dense, cum, line[:, 0]), np.interp(dense, cum, line[:, 1])], 1)
        cand = sorted(set(np.concatenate([np.asarray(c, int) for c in tree.query_ball_point(pts, 0.5 * h)])))
        cand = np.array([c for c in cand if lat.cos2_theta[c] < 0.5], dtype=np.int64)
        # order from the mouth inward by distance from the pith, descending
        rmid = np.hypot(*(mids0[cand] - pith).T) if len(cand) else np.zeros(0)
        cand = cand[np.argsort(-rmid)]
        springs_of.append(cand)
        sfrac.append(np.clip((rmid[np.argsort(-rmid)].max() - rmid[np.argsort(-rmid)]) / max(cum[-1], 1e-12), 0, 1)
                     if len(cand) else np.zeros(0))
    return springs_of, sfrac


def _synthetic_state(k: int, S: int, lat, spec, shrink: float, max_width: float, n_cracks: int,
                     opened, wscale, lines, springs_of, sfrac, break_section):
    """Section k of the fixture: the shrunk positions, the broken springs and the
    open cracks with their widths."""
    fac = 1.0 - shrink * (k / max(S - 1, 1))
    pos = lat.positions * fac
    broken = (break_section >= 0) & (break_section <= k)
    opening = np.zeros(lat.n_springs)
    cracks = []
    for i in range(n_cracks):
        if k < opened[i]:
            continue
        grow = (k - opened[i] + 1) / max(S - opened[i], 1)
        w0 = max_width * wscale[i] * grow
        line = lines[i] * fac
        seg = np.hypot(*np.diff(line, axis=0).T)
        cum = np.concatenate([[0], np.cumsum(seg)])
        width = w0 * (1.0 - cum / cum[-1]) ** 0.8
        sp = springs_of[i]
        opening[sp] = np.maximum(opening[sp], w0 * (1.0 - sfrac[i]) ** 0.8)
        cracks.append(Crack(id=i, kind="radial_check", springs=sp.astype(np.int32), polyline=line,
                            width=width, length=float(cum[-1]), depth=float(cum[-1]),
                            opened_section=int(opened[i]), reaches_surface=True))
    return SectionState(index=k, time=spec.years * k / max(S - 1, 1), positions=pos,
                        broken=broken, opening=opening, moisture=None, mc_mean=0.15,
                        mc_surface=0.15, mc_core=0.15, energy=0.0, residual=0.0,
                        n_solves=0, n_breaks=int(broken.sum()), cracks=cracks)
