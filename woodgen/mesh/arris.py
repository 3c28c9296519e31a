"""The arris (the edge where the side meets an end face) rounded in the mesh as
the log weathers.

Weathering erodes wood surfaces outdoors at about 6 mm per century for most
softwoods, 3 mm for dense hardwoods and up to 12 mm for light softwoods such as
western redcedar (Williams, Wood Handbook FPL-GTR-190, 2010, ch. 16; Feist &
Hon 1984); an arris is attacked from two faces, one of them end grain (which
takes up water and checks first), and rounds faster than a flat face erodes.
The rounding radius here grows linearly with the years outdoors::

    b(t, theta, end) = EDGE_FACTOR * erosion * t * g_end(theta)

``erosion`` the species' rate (``erosion_mm_per_century`` in its file, the
figure the textures' relief erodes by; ``spec.arris_rate`` replaces the product
``EDGE_FACTOR * erosion``), ``g_end`` a seeded smooth
variation along each end's edge (:data:`VARIATION`, :data:`MODES`: it is not a
machined fillet), 0 at Section 0 of a fresh-cut log. :data:`EDGE_FACTOR` is a
woodgen estimate (no measured rate of arris rounding was found).

The map (:meth:`Arris.apply`), in the straight frame before the stem form
(:mod:`.form`), in polar coordinates about the pith (``r``, ``theta``), with
``a = L/2 - |x|`` the depth from the nearer end plane and ``B`` the row extent
(the largest radius at the build's Section), for ``a <= B``::

    phi = pi/2 (1 - a / B)                 # 0 at the row a = B, pi/2 at the end
    c(a) = b (1 - cos phi)                 # radial pull-back
    a'   = A (w (1 - sin phi) + (1 - w) (1 - 2 phi / pi)),  A = max(b, AXIAL_FLOOR B), w = b / A
    r'   = r (1 - c(a) / R(theta))         # R the outline's polar radius

at the rows ``a = k B / n`` and linear in ``a`` between them (as the mesh
is: a triangle between two rows keeps its points in line along the log, so
none folds over the curve), and for ``B < a <= 2 B`` the rows are stretched back linearly (``a'`` from ``A``
to ``2 B``, ``c = 0``); identity beyond. Where ``b >= AXIAL_FLOOR B`` the side
(``r = R``) maps onto a quarter circle of radius ``b`` from ``a' = b`` on the
side to an inset of ``b`` on the end face (tangent to both); smaller radii (the
early Sections of the stable topology, whose rows are the last Section's) keep
the axial extent ``AXIAL_FLOOR B`` so the rows do not crowd into slivers. Each
plane ``a`` = const is scaled about the pith along rays (the whole end face
shrinks by ``b / R``, 1-3 %, so its triangles keep their shape) and ``a'`` is
increasing in ``a``: the map keeps ``theta``, is injective in every half-plane
``theta`` = const, hence injective, so a closed mesh without self-intersections
stays so, the side, the end faces and the crack walls alike (a check's mouth
at the outline rounds with the side). The mouths' edges along the end face
(crack wall meeting end face) are not rounded in the mesh: the normal map does
that (:mod:`woodgen.appearance.textures`).

Rows: the mesh has rows at the planes ``a = k B / n`` (k = 1..n) and
``a = 2 B`` at each end (:meth:`Arris.planes`), ``n =``
:data:`ROWS` or fewer so rows stay :data:`SLIVER_ROWS` quantisation steps apart
(a radius under two such steps is not put in the mesh at all). They are built
in before the boolean: the prism's side has a ring of vertices at each plane
(each strip between two its own manifold3d original id, so the boolean's
simplification keeps them) and each crack cutter's lobe a row there
(:func:`.crack_volumes._lobe_rows`); the slicer after the boolean
(:func:`.form.slice_at_knots`, with the stem form's planes) then finds their
vertices on the planes and cuts only what crosses between. At the default (256
outline segments) that is 2 x 4 rows of quads, 4,096 side triangles, and a few
more at each crack mouth: a Norway spruce 0.3 m x 1 m at 10 years has 1.34x the
square log's triangles (slicing the boolean's long side slivers instead gave
2.9x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Rounding radius growth over the face erosion rate (woodgen estimate: an arris
#: weathers from two faces, one of end grain, several times faster than a face).
EDGE_FACTOR = 5.0
#: Relative amplitude (standard deviation) of the radius along the edge, and the
#: Fourier modes of that variation (amplitude falling as 1/k).
VARIATION = 0.25
MODES = 6
#: Clip of the variation factor g.
G_RANGE = (0.4, 1.6)
#: Rows across the round (most).
ROWS = 3
#: Rows at least this many stem-form slivers apart (woodgen.mesh.form.SLIVER of
#: the length: Draco's 14-bit quantisation steps x 4).
SLIVER_ROWS = 2.0
#: Smallest axial extent of the round, as a fraction of the row extent B.
AXIAL_FLOOR = 0.5
#: Largest mean radius, as a fraction of the diameter and of the length.
MAX_OF_DIAMETER = 0.06
MAX_OF_LENGTH = 0.04


def mean_radius(spec, years: float) -> float:
    """Mean rounding radius of the arris after ``years`` outdoors, m (capped at
    :data:`MAX_OF_DIAMETER` of the diameter and :data:`MAX_OF_LENGTH` of the
    length)."""
    rate = growth_rate(spec)
    b = rate * max(float(years), 0.0)
    return float(min(b, MAX_OF_DIAMETER * float(spec.diameter), MAX_OF_LENGTH * float(spec.length)))


def growth_rate(spec) -> float:
    """Radius growth of the arris, m per year: ``spec.arris_rate`` (mm per year)
    or :data:`EDGE_FACTOR` times the species' erosion rate."""
    override = getattr(spec, "arris_rate", None)
    if override is not None:
        return float(override) * 1e-3
    return EDGE_FACTOR * float(spec.resolved_species().erosion_rate)


def _variation(seed: int) -> np.ndarray:
    """(2, MODES, 2) Fourier coefficients of g_end - 1 for the two ends."""
    rng = np.random.default_rng([int(seed), 0xA7715])
    k = np.arange(1, MODES + 1, dtype=float)
    c = rng.normal(size=(2, MODES, 2)) / k[None, :, None]
    # standard deviation of sum a cos + b sin over theta: sqrt(sum (a^2 + b^2) / 2)
    sd = np.sqrt(0.5 * (c ** 2).sum(axis=(1, 2)))
    return c * (VARIATION / sd)[:, None, None]


def _g(coeffs: np.ndarray, end: np.ndarray, theta: np.ndarray) -> np.ndarray:
    k = np.arange(1, coeffs.shape[1] + 1)
    ang = theta[:, None] * k[None, :]
    c = coeffs[end]  # (n, K, 2)
    g = 1.0 + (c[:, :, 0] * np.cos(ang) + c[:, :, 1] * np.sin(ang)).sum(axis=1)
    return np.clip(g, *G_RANGE)


@dataclass(frozen=True)
class Arris:
    """The arris model of one log: ``centre`` (2,) the pith at rest (straight
    frame), ``length`` (m), ``spec`` (for the radius), ``extent`` B (m, the row
    extent: the largest radius at the build's Section), ``rows`` n (0: no round
    in the mesh), ``coeffs`` the seeded variation."""

    length: float
    extent: float
    rows: int
    coeffs: np.ndarray
    rate: float  # m per year
    cap: float  # largest mean radius, m

    def mean(self, years: float) -> float:
        return float(min(self.rate * max(float(years), 0.0), self.cap))

    def radius(self, years: float, theta, end) -> np.ndarray:
        """Rounding radius (m) at polar angles ``theta`` about the pith of end
        ``end`` (0: x = -L/2, 1: x = +L/2) after ``years``; at most the extent."""
        theta = np.atleast_1d(np.asarray(theta, float))
        end = np.broadcast_to(np.asarray(end, np.int64), theta.shape)
        b = self.mean(years) * _g(self.coeffs, end, theta)
        return np.minimum(b, self.extent) if self.extent > 0 else np.zeros_like(b)

    def planes(self) -> np.ndarray:
        """Axial positions (m) of the rows the mesh is sliced at, both ends."""
        if self.rows == 0:
            return np.zeros(0)
        a = np.concatenate([np.arange(1, self.rows + 1) * self.extent / self.rows, [2.0 * self.extent]])
        h = 0.5 * self.length
        return np.sort(np.concatenate([-h + a, h - a]))

    def _smooth(self, a: np.ndarray, b: np.ndarray):
        """The round's (pull-back c, new depth a') at depths ``a`` <= B (the
        quarter circle, or the flattened one under AXIAL_FLOOR)."""
        B = self.extent
        A = np.maximum(b, AXIAL_FLOOR * B)
        w = b / A
        phi = 0.5 * math.pi * (1.0 - a / B)
        c = b * (1.0 - np.cos(phi))
        ap = A * (w * (1.0 - np.sin(phi)) + (1.0 - w) * (1.0 - phi / (0.5 * math.pi)))
        return c, ap

    def profile(self, a: np.ndarray, b: np.ndarray):
        """(pull-back c, new depth a') at depths ``a`` from the end plane for radii
        ``b`` (arrays of one shape): the round at the rows (a = k B / n), linear
        between them (as the mesh between two rows is; so points of a triangle
        between two rows stay in line along the log and no sliver folds over),
        then the stretch back to the row at 2 B."""
        B = self.extent
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        c = np.zeros_like(a)
        ap = a.copy()
        if B <= 0 or self.rows == 0:
            return c, ap
        n = self.rows
        near = a <= B
        an, bn = a[near], b[near]
        k = np.minimum(np.floor(an / B * n), n - 1)
        a0, a1 = k * B / n, (k + 1) * B / n
        t = (an - a0) / (a1 - a0)
        c0, p0 = self._smooth(a0, bn)
        c1, p1 = self._smooth(a1, bn)
        c[near] = c0 + t * (c1 - c0)
        ap[near] = p0 + t * (p1 - p0)
        A = np.maximum(b, AXIAL_FLOOR * B)
        mid = (a > B) & (a <= 2.0 * B)
        ap[mid] = A[mid] + (a[mid] - B) * (2.0 * B - A[mid]) / B
        return c, ap

    def apply(self, uv: np.ndarray, x: np.ndarray, years: float, outline: np.ndarray, centre):
        """Map straight-frame points ``uv`` (n, 2) at axial positions ``x`` (n,) to
        the rounded log after ``years``: (uv' (n, 2), x' (n,)). ``outline`` (m, 2)
        the Section's outline (its polar radius about ``centre``, the pith at this
        Section, scales the pull-back). Identity where the radius is 0."""
        uv = np.asarray(uv, float)
        x = np.asarray(x, float)
        if self.rows == 0 or self.mean(years) <= 0.0:
            return uv.copy(), x.copy()
        h = 0.5 * self.length
        a = h - np.abs(x)
        sel = np.flatnonzero(a <= 2.0 * self.extent * (1 + 1e-12))
        out_uv, out_x = uv.copy(), x.copy()
        if len(sel) == 0:
            return out_uv, out_x
        c0 = np.asarray(centre, float)
        q = uv[sel] - c0
        theta = np.arctan2(q[:, 1], q[:, 0])
        end = (x[sel] > 0).astype(np.int64)
        b = self.radius(years, theta, end)
        c, ap = self.profile(a[sel], b)
        R = polar_radius(outline, c0, theta)
        k = 1.0 - c / R
        out_uv[sel] = c0 + q * k[:, None]
        out_x[sel] = np.sign(x[sel]) * (h - ap)
        return out_uv, out_x


def polar_radius(outline: np.ndarray, centre, theta: np.ndarray) -> np.ndarray:
    """The outline's radius about ``centre`` at polar angles ``theta``
    (piecewise linear in the angle between its points, periodic)."""
    d = np.asarray(outline, float) - np.asarray(centre, float)
    ang = np.arctan2(d[:, 1], d[:, 0])
    rad = np.hypot(d[:, 0], d[:, 1])
    o = np.argsort(ang, kind="stable")
    return np.interp(np.asarray(theta, float), ang[o], rad[o], period=2.0 * math.pi)


def resolve_arris(spec, years: float) -> Arris:
    """The :class:`Arris` of ``spec`` with its rows for the radius after ``years``
    (the build's Section): extent B the largest radius along either end's edge,
    rows as many as fit (:data:`ROWS`, :data:`SLIVER_ROWS`)."""
    from .form import SLIVER

    L, D = float(spec.length), float(spec.diameter)
    rate = growth_rate(spec)
    cap = min(MAX_OF_DIAMETER * D, MAX_OF_LENGTH * L)
    coeffs = _variation(spec.seed)
    probe = Arris(length=L, extent=math.inf, rows=0, coeffs=coeffs, rate=rate, cap=cap)
    th = np.linspace(-math.pi, math.pi, 721)
    gmax = max(float(_g(coeffs, np.full(len(th), e), th).max()) for e in (0, 1))
    B = probe.mean(years) * gmax
    step = SLIVER_ROWS * SLIVER * L
    n = int(min(ROWS, math.floor(B / step))) if B > 0 else 0
    if n < 2:  # a radius under two rows' spacing: not in the mesh
        n, B = 0, 0.0
    return Arris(length=L, extent=float(B), rows=n, coeffs=coeffs, rate=rate, cap=cap)
