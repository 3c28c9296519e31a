"""Kernels of the cohesive sawtooth (:mod:`woodgen.simulation.softening`, and the break
events' tooth steps). numpy twins in ``tests/twins/simulation.py``."""

from __future__ import annotations

import numpy as np
import numba as nb


@nb.njit(cache=True, inline="always")
def _tooth(mu, teeth, i):
    """Tooth ``i`` (float; 0 = intact) of one spring: ``(d_i, kappa_i)``, see
    :func:`woodgen.simulation.softening.tooth`."""
    if i <= 0.0:
        return 1.0, 1.0
    d = 1.0 + i * (mu - 1.0) / teeth
    return d, (mu - d) / (mu - 1.0) / d

@nb.njit(cache=True)
def tooth(mu, teeth, i):
    """Elementwise :func:`woodgen.simulation.softening.tooth`: ``(d, kappa)`` of tooth ``i[s]``
    (float64) of springs with envelope end ``mu[s]`` and ``teeth[s]`` teeth."""
    m = len(mu)
    d = np.empty(m)
    kappa = np.empty(m)
    for s in range(m):
        d[s], kappa[s] = _tooth(mu[s], teeth[s], i[s])
    return d, kappa

@nb.njit(cache=True, inline="always")
def _sawtooth_work(mu, teeth):
    w = 0.5
    d_prev = 1.0
    for i in range(1, teeth):
        d, kappa = _tooth(mu, teeth, float(i))
        w += 0.5 * kappa * (d * d - d_prev * d_prev)
        d_prev = d
    return w

@nb.njit(cache=True)
def sawtooth_work(mu, teeth):
    """Work, in units of ``F_c D_c``, to take each spring through all its teeth to
    broken: each tooth loads along its secant stiffness from the previous peak's
    elongation to its own, and the spring breaks at its last peak (0.5 for one
    tooth: brittle)."""
    out = np.empty(len(mu))
    for s in range(len(mu)):
        out[s] = _sawtooth_work(mu[s], teeth[s])
    return out

@nb.njit(cache=True)
def sawtooth_envelope(target, teeth, iterations):
    """Envelope end ``mu`` (over ``D_c``) for which each spring's sawtooth of
    ``teeth`` teeth dissipates ``target`` (units of ``F_c D_c``, > 0.5): the work
    grows with ``mu`` from 0.5 at 1, so ``hi`` doubles from ``2 target`` until it
    brackets the target, then ``iterations`` bisection steps."""
    mu = np.empty(len(target))
    for s in range(len(target)):
        t = target[s]
        lo = 1.0
        hi = 2.0 * t
        while _sawtooth_work(hi, teeth[s]) < t:
            hi *= 2.0
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            if _sawtooth_work(mid, teeth[s]) < t:
                lo = mid
            else:
                hi = mid
        mu[s] = 0.5 * (lo + hi)
    return mu
