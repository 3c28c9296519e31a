"""Cohesive softening of lattice springs: a sawtooth of brittle teeth.

A brittle spring lattice dissipates ``0.5 k (eps_c L)^2`` when a spring breaks, so
the fracture energy of the lattice, per unit crack area, shrinks with the spacing
``h`` (as ``f_t^2 h / E``): the median spring of a 0.3 m hinoki lattice dissipates
27 J/m^2 of its facet at 10k nodes, 14 J/m^2 at 50k and 7 J/m^2 at 200k, against
200-300 J/m^2 measured for softwoods perpendicular to the grain. A finer lattice is
a more brittle wood, and its cracks run further: the total crack length grew
1.1 -> 4.2 m from 10k to 50k nodes with brittle springs.

The remedy (Hillerborg's fictitious crack, in lattice form): a spring that reaches
its strength does not break but softens along a linear envelope, force falling
from ``F_c`` at elongation ``D_c`` to zero at ``D_u``, with ``D_u`` set so the
energy it dissipates is the wood's fracture energy ``G_f`` times the spring's share
of the crack surface (its facet: the dual Voronoi edge, ``2 A / L`` with ``A`` a
third of the adjacent triangles' area). The envelope is followed by a sawtooth
(Rots & Invernizzi 2004; Rots, Belletti & Invernizzi 2008): ``n`` linear teeth,
tooth ``i`` a spring of reduced stiffness ``k_i`` that "breaks" (steps to the next
tooth) when its force reaches the envelope. So the lattice stays linear between
events and the event-driven breaking of :mod:`woodgen.simulation` applies
unchanged; a spring past its last tooth is broken (a crack). The envelope is
scaled so the sawtooth, not the envelope, dissipates ``G_f`` per facet.

With ``D_u / D_c <= 1`` (a coarse lattice whose brittle springs already dissipate
``G_f``) the spring stays brittle: one tooth.

Units: elongations relative to ``D_c`` (so ``d_0 = 1``), stiffness relative to the
intact spring (``kappa_0 = 1``).
"""

from __future__ import annotations

import numpy as np

#: Teeth per spring (1 = brittle).
TEETH = 8


def spring_facets(positions: np.ndarray, springs: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(M,) facet length of each spring, m: ``2 A / L``, ``A`` a third of the area
    of the triangles on either side (the dual Voronoi edge on an equilateral
    lattice, ``h / sqrt(3)``)."""
    n = len(positions)
    p = positions[triangles]
    area = 0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                        - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    e = np.sort(e, axis=1).astype(np.int64)
    code = e[:, 0] * n + e[:, 1]
    scode = springs[:, 0].astype(np.int64) * n + springs[:, 1]
    order = np.argsort(scode, kind="stable")
    idx = order[np.searchsorted(scode, code, sorter=order)]
    share = np.bincount(idx, weights=np.tile(area / 3.0, 3), minlength=len(springs))
    d = positions[springs[:, 1]] - positions[springs[:, 0]]
    return 2.0 * share / np.hypot(d[:, 0], d[:, 1])


def _teeth(mu: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Teeth i = 0..n-1 with peaks on the envelope ``f = (mu - d) / (mu - 1)`` at
    ``d_i = 1 + i (mu - 1) / n``: (n, M) peak elongations ``d_i`` and stiffness
    fractions ``kappa_i = f_i / d_i``."""
    i = np.arange(n, dtype=float)[:, None]
    d = 1.0 + i * (mu - 1.0) / n
    return d, (mu - d) / (mu - 1.0) / d


def _work(mu: np.ndarray, n: int) -> np.ndarray:
    """Work (in units of F_c D_c) to take a spring through all n teeth to broken:
    each tooth loads along its secant stiffness from the previous peak's elongation
    to its own peak, and the spring breaks at the last peak."""
    d, kappa = _teeth(mu, n)
    w = 0.5 * np.ones_like(mu)
    for i in range(1, n):
        w += 0.5 * kappa[i] * (d[i] ** 2 - d[i - 1] ** 2)
    return w


def sawtooth(target: np.ndarray, n: int = TEETH) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Teeth for springs that must dissipate ``target`` (in units of ``F_c D_c``;
    brittle = 0.5).

    Linear softening from the strength at ``d = 1`` to zero at ``d = mu``, sampled
    by ``n`` evenly spaced secant teeth whose peaks lie on it. A secant sawtooth
    dissipates less than its envelope (0.6-0.8 of it for 6 teeth), so ``mu`` is
    found (bisection) for which the sawtooth itself dissipates the target: the
    fracture energy is exact, the critical opening ``mu D_c`` longer than the
    envelope's by that fraction. (Raising the peaks instead, Rots et al.'s ripple
    band, keeps the opening but makes the teeth nearly flat, perfectly plastic, for
    the long envelopes of fine lattices: measured at 50k nodes, the softening then
    spread over 9,500 springs and no crack localised.)

    Returns ``(d, kappa, teeth)``: (n, M) peak elongations over ``D_c`` and
    stiffness fractions of each tooth, and (M,) the number of teeth of each spring
    (1 where ``target <= 0.5``: brittle; ``d`` and ``kappa`` of unused teeth are 1).
    """
    target = np.asarray(target, dtype=float)
    m = len(target)
    soft = target > 0.5 * (1.0 + 1e-9)
    d = np.ones((n, m))
    kappa = np.ones((n, m))
    if n == 1 or not soft.any():
        return d, kappa, np.ones(m, np.int32)
    t = target[soft]
    # W(mu) increases from 0.5 at mu = 1; W(2 t) < t (the envelope's area is t)
    lo, hi = np.ones_like(t), 2.0 * t
    while True:
        short = _work(hi, n) < t
        if not short.any():
            break
        hi[short] *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        low = _work(mid, n) < t
        lo = np.where(low, mid, lo)
        hi = np.where(low, hi, mid)
    ds, ks = _teeth(0.5 * (lo + hi), n)
    d[:, soft] = ds
    kappa[:, soft] = ks
    return d, kappa, np.where(soft, n, 1).astype(np.int32)
