"""Bark on the log's side: its pieces, when they fall, and how it slows drying.

The layout lives on the log's side surface, parametrised by ``(u, x)``: ``u`` the
arc fraction of the lattice's outline at rest (0 at boundary node 0,
counter-clockwise, as the mesh's side UVs), ``x`` along the log (m, centred).

Pieces (a fracture process, after Lefebvre & Neyret, "Synthesizing bark", EGWR
2002): as a stem grows its bark ring is stretched around the circumference and
breaks where its strength is lowest; a fracture unloads the bark on either side
of it over about a piece's width (its stress shadow), so the next fracture opens
where the bark is still loaded. Seeded flaws of random strength are taken in
order of strength, weakest first, and each becomes a fissure unless it lies in
the shadow of one already open: random sequential adsorption in 1D, whose
jamming spacing is ``shadow / 0.7476`` on average with a narrow spread (what
gives bark its regular-but-not-periodic fissures). Around the log the shadow
is the species' piece width; along each column between two fissures the same
process, with the piece length, breaks it into pieces (long strips for hinoki
and sugi, short plates for pines and spruce, long ridges for oak and Douglas
fir; ``pattern`` changes their profile in the mesh and their texture). Where a
check opens in the wood the bark over it splits (:mod:`woodgen.mesh.bark` cuts
the pieces at the check's mouth).

Loosening outdoors: each column gets a seeded factor on the species'
loosening time (fungi and bark beetles work unevenly around a log); a piece
of column j falls at ``onset + tau_j * E`` with ``E`` drawn from the unit
exponential by sampling stratified by area within the column, so the attached area of
a column follows ``exp(-(t - onset) / tau_j)`` after the onset (the expected
law, closely, for any length) and pieces fall whole. Sources of the onset and
time: the species' ``[bark]`` table (decay-class descriptions of downed logs,
Maser et al. 1979 and Harmon et al. 1986; woodgen estimates per species).

Drying (:class:`BarkCover`, used by :class:`woodgen.simulation.moisture.MoistureField`):
bark adds a series resistance ``R`` (s/m, the species'
``moisture_resistance``, scaled by thickness over the species' figure) to
the surface emission over the part of the outline it covers, so there the
coefficient is ``1 / (1/S + R)``. The cross-section model has no length, so
each outline node sees the expected covered share of its column along the log
at time t: ``(1 - fissure share) * exp(-max(0, t - onset) / tau_j)``. A
function of the lattice, the figures and the seed only (not the log's length),
so the simulation stays independent of the mesh's length and the forked
moisture process computes the same bits.

Outlines (what makes the pieces read as bark, not staves). The fissures are
not lines of constant ``u``: fissure j's centre is a seeded curve
``curve_u(j, x) = col_u[j] + amp_j * n_j(x)`` of x (:meth:`BarkLayout.curve_u`;
``n_j`` a Catmull-Rom spline through seeded node values in [-1, 1], every
:data:`WANDER` wavelength of the pattern; piecewise linear for plates, whose
fissures kink where the plates' ends meet them), shared by the two pieces on
either side of it, so a fissure stays a fissure. Its width and depth vary
along it (:meth:`BarkLayout.half_u`, :meth:`BarkLayout.depth`): for ridges
from near nothing (two ridges merge, then part again: anastomosing furrows) to
half again the species' width. Amplitudes are bounded so a column never
narrows below :data:`MIN_COLUMN_SHARE` of its width. The ends of the pieces
(the cross fissures along each column) are slanted, jagged lines
(:meth:`BarkLayout.break_x`: a seeded slope and jag nodes across the column),
shared by the two pieces they part; where a column's cross fissure meets the
fissure beside it the two form a T or, slanted, a Y, never an X (neighbouring
columns break at independent x). None of this moves the columns, the fall
times or the drying (the fissure share the cover uses is the mean's).

Lifting: a piece loosens before it falls. Over :data:`LIFT_YEARS` before its
fall (from half the onset at the earliest) its phase (:meth:`BarkLayout.lift_phase`) grows from 0 to 1, and the mesh
lifts it off the wood by up to the pattern's :data:`LIFT_MM`, edges first
(:mod:`woodgen.mesh.bark`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

#: Jamming coverage of 1D random sequential adsorption (Renyi's parking constant):
#: mean spacing of the fissures = shadow / this.
PARKING = 0.7476
#: Spread of a fracture's stress shadow (log-normal sigma): uneven piece widths.
SHADOW_SIGMA = 0.35
#: The same along the log: cross fractures vary more (no rows of equal plates).
ROW_SHADOW_SIGMA = 0.6
#: Spread of the per-column loosening-time factor (log-normal sigma).
COLUMN_TAU_SIGMA = 0.35
#: Relative spread of the crown thickness between pieces (uniform +-).
THICKNESS_SPREAD = 0.12
#: Spread of the fracture's stress shadow round the log per pattern (log-normal
#: sigma): ridges and plates vary more in width than the fibrous strips.
PATTERN_SHADOW_SIGMA = {"ridges": 0.55, "plates": 0.5, "strips": 0.4}
#: Wander of the fissure centre lines: (wavelength over the piece length or
#: width, amplitude over the narrower neighbouring column's width).
WANDER = {"ridges": (("length", 0.35), 0.32), "plates": (("length", 0.4), 0.3),
          "strips": (("length", 0.5), 0.16)}
#: Range of a fissure's width factor along it (over the species' width); the
#: depth factor follows it (a narrow furrow is shallow: two ridges merging).
FISSURE_WIDTH_RANGE = {"ridges": (0.05, 1.7), "plates": (0.08, 1.6), "strips": (0.3, 1.3)}
#: No column is narrower anywhere than this share of its mean width.
MIN_COLUMN_SHARE = 0.35
#: Ends of pieces: largest slope of a cross fissure across its column (m/m),
#: and the jag's amplitude over the column's width; jag nodes across a column.
BREAK_SLOPE = {"ridges": 0.25, "plates": 0.5, "strips": 0.6}
BREAK_JAG = {"ridges": 0.12, "plates": 0.1, "strips": 0.35}
#: Spiral grain of the strips: the fissures' slope round the log, degrees (woodgen
#: estimate: hinoki and sugi bark strips wind slightly round the stem).
SPIRAL_DEGREES = {"strips": 2.5}
BREAK_NODES = 6
#: A piece loosens this long before it falls (years), lifting off the wood by
#: up to this much (mm) at its edges.
LIFT_YEARS = 1.25
LIFT_MM = {"ridges": 3.0, "plates": 3.5, "strips": 5.0}


def rest_arc(lattice) -> np.ndarray:
    """Arc fraction (0..1) of every boundary node of the outline at rest, from
    boundary node 0, counter-clockwise (the order of ``lattice.boundary``)."""
    p = np.asarray(lattice.positions, float)[lattice.boundary]
    seg = np.hypot(*(np.roll(p, -1, axis=0) - p).T)
    s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    return s / seg.sum()


def _breaks(rng, extent: float, spacing: float, sigma: float = None) -> np.ndarray:
    """Fissure positions in [0, extent) by the stress-shadow fracture process
    (module docstring): flaws at uniform positions with random strengths,
    weakest first, each kept unless within the mean of its and a kept one's
    shadow (about ``PARKING * spacing``, log-normal by :data:`SHADOW_SIGMA`)."""
    n = max(int(np.ceil(8.0 * extent / spacing)), 1)
    pos = rng.uniform(0.0, extent, n)
    strength = rng.weibull(6.0, n)
    # each fracture's shadow varies with the bark's local toughness (log-normal)
    sigma = SHADOW_SIGMA if sigma is None else sigma
    shadow = PARKING * spacing * np.exp(sigma * rng.standard_normal(n) - 0.5 * sigma ** 2)
    kept, kept_shadow = np.empty(0), np.empty(0)
    for i in np.argsort(strength, kind="stable"):
        if kept.size == 0 or np.all(np.abs(kept - pos[i]) >= 0.5 * (kept_shadow + shadow[i])):
            kept = np.append(kept, pos[i])
            kept_shadow = np.append(kept_shadow, shadow[i])
    return np.sort(kept)


@dataclass
class BarkLayout:
    """The pieces of a log's bark. Column j spans ``u`` from ``col_u[j]`` to
    ``col_u[j+1]`` (fractions of the rest outline; the last ends at 1); piece k
    lies in column ``col[k]``, ``x0[k]..x1[k]`` along the log, crown thickness
    ``crown[k]`` (m), falling at ``fall[k]`` years."""

    figures: dict
    col_u: np.ndarray  # (C+1,) fissure positions around, 0 first, 1 last
    col_tau: np.ndarray  # (C,) loosening time of each column, years
    col: np.ndarray  # (P,) int
    x0: np.ndarray
    x1: np.ndarray
    crown: np.ndarray
    fall: np.ndarray
    perimeter: float  # m (green)
    length: float
    # outlines (module docstring): fissure curves, their widths, the pieces' ends
    wander_amp: np.ndarray = None  # (C,) amplitude of fissure j's centre line, arc fraction
    wander_nodes: np.ndarray = None  # (C, K) node values in [-1, 1]
    wander_step: float = 1.0  # m between nodes
    wander_smooth: bool = True  # Catmull-Rom (else piecewise linear)
    width_nodes: np.ndarray = None  # (C, K) width factor of fissure j along x
    break_of: np.ndarray = None  # (P, 2) cross fissure at each piece's start and end (-1: the log's end)
    break_x0: np.ndarray = None  # (B,) nominal x of each cross fissure
    break_dev: np.ndarray = None  # (B, BREAK_NODES) its x offset (m) at evenly spaced s across the column
    spiral: float = 0.0  # arc fraction per m along the log every fissure drifts by (spiral grain)

    @property
    def pattern(self) -> str:
        return self.figures.get("pattern", "ridges")

    def _spline(self, nodes: np.ndarray, j, x) -> np.ndarray:
        """Interpolate ``nodes[j]`` at x (node i at ``-L/2 + (i - 1) * step``)."""
        t = (np.asarray(x, float) + 0.5 * self.length) / self.wander_step + 1.0
        K = nodes.shape[1]
        i = np.clip(np.floor(t).astype(np.int64), 1, K - 3)
        f = np.clip(t - i, 0.0, 1.0)
        j = np.asarray(j, np.int64) % nodes.shape[0]
        p1, p2 = nodes[j, i], nodes[j, i + 1]
        if not self.wander_smooth:
            return p1 + (p2 - p1) * f
        p0, p3 = nodes[j, i - 1], nodes[j, i + 2]
        v = 0.5 * ((2 * p1) + (-p0 + p2) * f + (2 * p0 - 5 * p1 + 4 * p2 - p3) * f * f
                   + (-p0 + 3 * p1 - 3 * p2 + p3) * f ** 3)
        return np.clip(v, -1.0, 1.0) if nodes is self.wander_nodes else v

    def curve_u(self, j, x) -> np.ndarray:
        """Arc fraction of fissure j's centre line at x (j = C is fissure 0 one turn on)."""
        j = np.asarray(j, np.int64)
        C = len(self.col_tau)
        base = np.where(j >= C, 1.0, 0.0) + self.col_u[j % C]
        x = np.asarray(x, float)
        if self.wander_amp is None:
            return base + 0.0 * x
        return base + self.spiral * x + self.wander_amp[j % C] * self._spline(self.wander_nodes, j % C, x)

    def width_factor(self, j, x) -> np.ndarray:
        """Width of fissure j at x over the species' fissure width."""
        if self.width_nodes is None:
            return np.ones(np.broadcast(np.asarray(j), np.asarray(x)).shape)
        lo, hi = FISSURE_WIDTH_RANGE[self.pattern]
        return np.clip(self._spline(self.width_nodes, np.asarray(j) % len(self.col_tau), x), lo, hi)

    def half_u(self, j, x) -> np.ndarray:
        """Half the width of fissure j at x, arc fraction."""
        return self.fissure_u * self.width_factor(j, x)

    def depth(self, j, x) -> np.ndarray:
        """Depth factor of fissure j at x (1: the species' relief; less where the furrow narrows)."""
        return np.clip(self.width_factor(j, x), 0.0, 1.0) ** 0.6

    def piece_u(self, k, x) -> tuple:
        """(left, right) arc fraction of piece k's long edges at x (its fissures' walls)."""
        c = np.asarray(self.col, np.int64)[k]
        return (self.curve_u(c, x) + self.half_u(c, x), self.curve_u(c + 1, x) - self.half_u(c + 1, x))

    def break_x(self, b, s) -> np.ndarray:
        """x of cross fissure b at column fraction s (0 at the column's left fissure, 1 at its right)."""
        b = np.asarray(b, np.int64)
        s = np.clip(np.asarray(s, float), 0.0, 1.0)
        if len(self.break_x0) == 0:  # no cross fissure on the log: callers mask these out
            return np.zeros(np.broadcast(b, s).shape)
        if self.break_dev is None:
            return self.break_x0[b] + 0.0 * s
        n = self.break_dev.shape[1]
        t = s * (n - 1)
        i = np.clip(np.floor(t).astype(np.int64), 0, n - 2)
        f = t - i
        d = self.break_dev[b, i] * (1 - f) + self.break_dev[b, i + 1] * f
        return self.break_x0[b] + d

    def column_s(self, j, u, x) -> np.ndarray:
        """Column fraction of arc fraction u at x in column j (0 on its left fissure's centre, 1 on its right's)."""
        a, b = self.curve_u(j, x), self.curve_u(np.asarray(j) + 1, x)
        return (np.asarray(u, float) - a) / np.maximum(b - a, 1e-12)

    def end_x(self, k, s) -> tuple:
        """(start, end) x of piece k at column fraction s: its cross fissures less half
        their width (the log's ends where it has none)."""
        half = 0.5 * self.figures["fissure_width"]
        k = np.asarray(k, np.int64)
        b0, b1 = self.break_of[k, 0], self.break_of[k, 1]
        if len(self.break_x0) == 0:  # no cross fissure on the log (short log, long pieces)
            shape = np.broadcast(b0, np.asarray(s, float)).shape
            return np.full(shape, -0.5 * self.length), np.full(shape, 0.5 * self.length)
        lo = np.where(b0 >= 0, self.break_x(np.maximum(b0, 0), s) + half, -0.5 * self.length)
        hi = np.where(b1 >= 0, self.break_x(np.maximum(b1, 0), s) - half, 0.5 * self.length)
        return lo, hi

    def lift_phase(self, t: float) -> np.ndarray:
        """(P,) how far each piece has loosened at t: 0 until :data:`LIFT_YEARS`
        before its fall (and never before half the loosening onset: fresh bark
        is tight), rising linearly to 1 at it (0 again once fallen)."""
        t = float(t)
        start = np.maximum(self.fall - LIFT_YEARS, 0.5 * float(self.figures["loosening_onset"]))
        p = np.clip((t - start) / np.maximum(self.fall - start, 1e-9), 0.0, 1.0)
        return np.where(self.fall > t, p, 0.0)

    def lift_mm(self) -> float:
        return LIFT_MM[self.pattern]

    @property
    def fissure_u(self) -> float:
        """Half the fissure width as an arc fraction (each piece's edge is this far in from its column's)."""
        return 0.5 * self.figures["fissure_width"] / self.perimeter

    def u_range(self, k) -> tuple:
        c = self.col[k]
        return self.col_u[c] + self.fissure_u, self.col_u[c + 1] - self.fissure_u

    def x_range(self) -> tuple[np.ndarray, np.ndarray]:
        """(P,) x0, x1 of each piece less half a fissure where it meets the next
        piece of its column (not at the log's ends)."""
        half = 0.5 * self.figures["fissure_width"]
        end = 0.5 * self.length - 1e-9
        return (np.where(self.x0 > -end, self.x0 + half, self.x0),
                np.where(self.x1 < end, self.x1 - half, self.x1))

    def areas(self) -> np.ndarray:
        """Area of each piece, m^2 (its rectangle on the green side surface)."""
        du = (self.col_u[self.col + 1] - self.col_u[self.col]) - 2.0 * self.fissure_u
        x0, x1 = self.x_range()
        return np.maximum(du, 0.0) * self.perimeter * np.maximum(x1 - x0, 0.0)

    def attached(self, t: float) -> np.ndarray:
        """(P,) bool: pieces still on the log at time t (years)."""
        return self.fall > float(t)

    def attached_fraction(self, t: float) -> float:
        """Attached bark area at t over the area at felling."""
        a = self.areas()
        return float(a[self.attached(t)].sum() / a.sum())

    def expected_fraction(self, t: float) -> float:
        """What the loosening rate says the attached fraction is at t: each
        column's ``exp(-max(0, t - onset) / tau_j)``, weighted by its area."""
        a = np.bincount(self.col, weights=self.areas(), minlength=len(self.col_tau))
        onset = self.figures["loosening_onset"]
        f = np.exp(-max(float(t) - onset, 0.0) / self.col_tau)
        return float((a * f).sum() / a.sum())


def columns(figures: dict, diameter: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(col_u (C+1,), col_tau (C,)): the fissures around the log (fractions of
    the outline; one always at 0, where the side's UVs wrap) and each column's
    loosening time. Depends on the figures, the diameter and the seed only."""
    rng = np.random.default_rng([int(seed), 0xBA4C])
    perim = np.pi * float(diameter)
    w = min(float(figures["piece_width"]), perim / 3.0)
    b = _breaks(rng, perim, w, PATTERN_SHADOW_SIGMA.get(figures.get("pattern"), SHADOW_SIGMA)) / perim
    b = b[(b > 0.5 * PARKING * w / perim) & (b < 1.0 - 0.5 * PARKING * w / perim)]
    col_u = np.concatenate([[0.0], b, [1.0]])
    tau = float(figures["loosening_time"]) * np.exp(
        COLUMN_TAU_SIGMA * rng.standard_normal(len(col_u) - 1) - 0.5 * COLUMN_TAU_SIGMA ** 2)
    return col_u, tau


#: Layouts made (:func:`layout`), by their inputs: the mesh builder asks for the
#: same log's at every Section and the bake at every Section's tile.
_LAYOUTS: dict = {}
_LAYOUTS_LOCK = threading.Lock()
_LAYOUTS_MAX = 16


def layout(figures: dict, diameter: float, length: float, seed: int) -> BarkLayout:
    """The bark's pieces on a log of ``diameter`` and ``length`` (m); made once
    for each set of inputs (treat the result as read-only)."""
    key = (tuple(sorted((k, v) for k, v in figures.items() if k != "sources")),
           float(diameter), float(length), int(seed))
    with _LAYOUTS_LOCK:
        hit = _LAYOUTS.get(key)
    if hit is not None:
        return hit
    lay = _make_layout(figures, diameter, length, seed)
    with _LAYOUTS_LOCK:
        if len(_LAYOUTS) >= _LAYOUTS_MAX:
            _LAYOUTS.pop(next(iter(_LAYOUTS)))
        _LAYOUTS[key] = lay
    return lay


def _make_layout(figures: dict, diameter: float, length: float, seed: int) -> BarkLayout:
    """:func:`layout`, computed."""
    col_u, col_tau = columns(figures, diameter, seed)
    rng = np.random.default_rng([int(seed), 0xBA4D])
    L = float(length)
    ell = float(figures["piece_length"])
    onset = float(figures["loosening_onset"])
    t = float(figures["thickness"])
    cols, x0s, x1s = [], [], []
    for j in range(len(col_u) - 1):
        xb = _breaks(rng, L, ell, ROW_SHADOW_SIGMA) if ell < 2.0 * L else np.empty(0)
        xb = xb[(xb > 0.3 * ell) & (xb < L - 0.3 * ell)]  # no sliver at the log's ends
        edges = np.concatenate([[0.0], xb, [L]]) - 0.5 * L
        cols += [j] * (len(edges) - 1)
        x0s.append(edges[:-1])
        x1s.append(edges[1:])
    col = np.asarray(cols, np.int64)
    x0, x1 = np.concatenate(x0s), np.concatenate(x1s)
    crown = t * (1.0 + THICKNESS_SPREAD * rng.uniform(-1.0, 1.0, len(col)))
    fall = np.empty(len(col))
    length_of = x1 - x0
    for j in range(len(col_u) - 1):
        # unit-exponential fall times stratified by area within the column: the
        # pieces in a random order take consecutive shares of the quantile range
        # by their length, each a uniform point within its share
        sel = np.flatnonzero(col == j)
        sel = sel[rng.permutation(len(sel))]
        w = length_of[sel] / length_of[sel].sum()
        q = np.cumsum(w) - w + rng.uniform(0.0, 1.0, len(sel)) * w
        fall[sel] = onset + col_tau[j] * -np.log1p(-np.minimum(q, 1.0 - 1e-12))
    lay = BarkLayout(figures=dict(figures), col_u=col_u, col_tau=col_tau, col=col, x0=x0, x1=x1,
                     crown=crown, fall=fall, perimeter=np.pi * float(diameter), length=L)
    _outlines(lay, int(seed))
    return lay


def _outlines(lay: BarkLayout, seed: int) -> None:
    """The fissure curves, their widths and the pieces' jagged ends (module
    docstring), in place; their own random stream (the columns and falls are
    unchanged by them)."""
    rng = np.random.default_rng([int(seed), 0xBA4E])
    fig, pat = lay.figures, lay.pattern
    L, perim = lay.length, lay.perimeter
    C = len(lay.col_tau)
    width = np.diff(lay.col_u)  # (C,) column j between fissure j and j + 1
    (_, lam_share), amp_share = WANDER[pat]
    lam = max(lam_share * float(fig["piece_length"]), 0.12)
    lam = min(lam, max(L / 3.0, 0.05))
    K = int(np.ceil(L / lam)) + 4
    lay.wander_step, lay.wander_smooth = lam, pat != "plates"
    lay.wander_nodes = rng.uniform(-1.0, 1.0, (C, K))
    lo, hi = FISSURE_WIDTH_RANGE[pat]
    lay.width_nodes = rng.uniform(lo, hi, (C, K))
    # fissure j lies between columns j - 1 and j: its amplitude by the narrower
    left = np.roll(width, 1)
    amp = amp_share * np.minimum(left, width)
    if C < 2:
        amp[:] = 0.0
    lay.wander_amp = amp
    lay.spiral = float(np.tan(np.radians(SPIRAL_DEGREES.get(pat, 0.0)))) / perim
    # no column narrower than MIN_COLUMN_SHARE of its width anywhere (sampled
    # at an eighth of the wavelength; the amplitudes either side shrink)
    xs = np.linspace(-0.5 * L, 0.5 * L, int(np.ceil(8 * L / lam)) + 1)
    j = np.arange(C)[:, None]
    for _ in range(12):
        lo_u, hi_u = lay.curve_u(j, xs) + lay.half_u(j, xs), lay.curve_u(j + 1, xs) - lay.half_u(j + 1, xs)
        short = (hi_u - lo_u).min(axis=1) < MIN_COLUMN_SHARE * width
        if not short.any():
            break
        f = np.where(short, 0.7, 1.0)
        lay.wander_amp = lay.wander_amp * np.minimum(f, np.roll(f, 1))
        if _ >= 8:  # and the fissures beside it narrow too
            lay.width_nodes[short] = np.minimum(lay.width_nodes[short], 1.0)
            lay.width_nodes[np.roll(short, 1)] = np.minimum(lay.width_nodes[np.roll(short, 1)], 1.0)
    # the pieces' ends: a cross fissure between consecutive pieces of a column
    P = len(lay.col)
    lay.break_of = np.full((P, 2), -1, np.int64)
    nxt = np.flatnonzero((lay.col[1:] == lay.col[:-1]))  # piece k ends where k + 1 starts
    B = len(nxt)
    lay.break_of[nxt, 1] = np.arange(B)
    lay.break_of[nxt + 1, 0] = np.arange(B)
    lay.break_x0 = lay.x1[nxt].astype(float).copy()
    w_m = width[lay.col[nxt]] * perim
    s = np.linspace(0.0, 1.0, BREAK_NODES)
    slope = rng.uniform(-1.0, 1.0, B) * BREAK_SLOPE[pat]
    jag = rng.uniform(-1.0, 1.0, (B, BREAK_NODES)) * BREAK_JAG[pat]
    dev = (slope[:, None] * (s[None, :] - 0.5) + jag) * w_m[:, None]
    # no end strays more than a quarter of the shorter piece it parts
    reach = 0.25 * np.minimum(lay.x1[nxt] - lay.x0[nxt], lay.x1[nxt + 1] - lay.x0[nxt + 1])
    big = np.abs(dev).max(axis=1)
    dev *= np.minimum(1.0, reach / np.maximum(big, 1e-12))[:, None]
    lay.break_dev = dev


class BarkCover:
    """The bark's surface resistance over a lattice's outline (module docstring).

    ``surface(t)`` is the per-node surface coefficient (m^2/s per node, the
    Robin term of :class:`woodgen.simulation.moisture.MoistureField`) at time t."""

    def __init__(self, lattice, figures: dict, seed: int, bare: np.ndarray, emission: float):
        diameter = 2.0 * float(lattice.outer_radius)
        col_u, self.col_tau = columns(figures, diameter, seed)
        self.onset = float(figures["loosening_onset"])
        self.bare = np.asarray(bare, float)  # S * outline length per node
        r = float(figures["moisture_resistance"]) * float(figures["thickness"]) / max(
            float(figures.get("species_thickness", figures["thickness"])), 1e-9)
        self.ratio = 1.0 / (1.0 + emission * r)  # S_bark / S
        u = rest_arc(lattice)
        self.nodes = np.asarray(lattice.boundary, np.int64)
        self.node_col = np.clip(np.searchsorted(col_u, u, side="right") - 1, 0, len(self.col_tau) - 1)
        perim = np.pi * diameter
        half = 0.5 * float(figures["fissure_width"]) / perim
        # share of each column covered by bark (less its two half fissures)
        width = np.diff(col_u)
        self.share = np.clip(1.0 - 2.0 * half / np.maximum(width, 1e-12), 0.0, 1.0)

    def covered(self, t: float) -> np.ndarray:
        """(B,) expected covered share of the outline at each boundary node."""
        f = np.exp(-max(float(t) - self.onset, 0.0) / self.col_tau)
        return (self.share * f)[self.node_col]

    def surface(self, t: float) -> np.ndarray:
        """(N,) surface coefficient per node at time t, m^2/s."""
        out = self.bare.copy()
        c = self.covered(t)
        out[self.nodes] *= (1.0 - c) + c * self.ratio
        return out
