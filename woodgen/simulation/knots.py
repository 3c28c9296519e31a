"""Knots: the branches a log grew around, as a seeded field the lattice, the mesh
and the appearance bake all read.

A branch starts at the pith, at the height the stem's leader reached the year it
was formed, and grows outward and upward at its insertion angle (measured from
the stem axis) while the stem lays rings over its base. While the branch lives
its wood is intergrown with the stem's (a *sound* or tight knot) and it thickens
every year, so the knot is a cone with its apex at the pith; when it dies it stops
thickening and the stem's new rings only enclose it (a *dead*, loose or encased
knot: bark and resin between the two woods, no fibres across the boundary); a
few years later the dead stub breaks off and is overgrown, and the rings beyond
that are clear wood. This is the time field of Larsson, Ijiri, Yoshida, Hennig
and Igarashi, "Procedural texturing of solid wood with knots" (ACM TOG 41(4),
SIGGRAPH 2022): the stem's growth time (here the ring position of
:mod:`.growth`) and each branch's skeleton, a knot live up to its branch's time
of death and dead beyond; woodgen writes its own, simpler version (straight
branch axes, a linear cone) and adds the mechanics.

Arrangement (per species, :func:`woodgen.species.load_knots`):

* ``whorl`` (pines, spruces, firs, larches): a whorl of branches a year, spaced
  along the stem by a year's height growth, their azimuths spread evenly round
  the stem with a seeded jitter; a few interwhorl branches between.
* ``scattered`` (hardwoods; the Cupressaceae's irregular branching): branches
  at a Poisson density along the stem, azimuths uniform.

Coordinates: ``z`` along the log, m, 0 at its -X end (the end whose face shows the
simulated section, :data:`SECTION_Z`) to ``length``; ring coordinates (r, phi)
of :class:`.growth.GrowthField`. A point (r, phi, z) lies in branch b when its
distance from b's axis is below the knot's radius at the axis point nearest it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Axial position of the simulated section in the log's frame, m from its -X
#: end: the lattice carries the knots that cross this plane.
SECTION_Z = 0.0
#: Arrangements of branches along a stem.
ARRANGEMENTS = ("whorl", "scattered")


@dataclass(frozen=True)
class KnotParams:
    """A species' branching (SI units, angles radians, times years).

    Attributes
    ----------
    arrangement : 'whorl' or 'scattered'
    whorl_spacing : float
        Height growth per year, m: the distance between whorls.
    branches_per_whorl : float
        Mean branches in a whorl (Poisson around it, at least 1).
    scattered_per_m : float
        Branches per m of stem outside whorls (interwhorl, or all of them).
    diameter : float
        Mean diameter of a branch at its base when it dies, m.
    diameter_cv : float
        Coefficient of variation of that diameter (log-normal).
    insertion_angle : float
        Angle between the branch and the stem axis, radians (pi/2: horizontal).
    life_years : float
        Mean years a branch lives (the sound knot's length in rings).
    occlusion_years : float
        Mean years from death until the dead stub is overgrown.
    """

    arrangement: str
    whorl_spacing: float
    branches_per_whorl: float
    scattered_per_m: float
    diameter: float
    diameter_cv: float
    insertion_angle: float
    life_years: float
    occlusion_years: float


def knot_params(species_key: str, spec=None) -> KnotParams | None:
    """The species' :class:`KnotParams` with a spec's ``knot_density`` (a factor on
    the number of branches) and ``knot_size`` (a factor on their diameter)
    applied; None when the spec turns knots off (``knots = 'off'`` or density 0)."""
    from ..species import load_knots

    if spec is not None and (getattr(spec, "knots", "on") == "off" or getattr(spec, "knot_density", None) == 0):
        return None
    k = load_knots(species_key)
    dens = getattr(spec, "knot_density", None) if spec is not None else None
    size = getattr(spec, "knot_size", None) if spec is not None else None
    dens = 1.0 if dens is None else float(dens)
    size = 1.0 if size is None else float(size)
    return KnotParams(arrangement=k["arrangement"], whorl_spacing=k["whorl_spacing"],
                      branches_per_whorl=k["branches_per_whorl"] * dens,
                      scattered_per_m=k["scattered_per_m"] * dens,
                      diameter=k["diameter"] * size, diameter_cv=k["diameter_cv"],
                      insertion_angle=k["insertion_angle"], life_years=k["life_years"],
                      occlusion_years=k["occlusion_years"])


@dataclass(frozen=True, eq=False)
class KnotField:
    """The branches of one log, K of them (module docstring).

    Attributes
    ----------
    z0 : (K,) axial position of the branch's origin at the pith, m.
    azimuth : (K,) ring-coordinate angle of the branch, radians.
    diameter : (K,) knot diameter once the branch has died, m.
    angle : (K,) insertion angle from the stem axis, radians.
    death : (K,) ring position (years from the pith) at which the branch died.
    occlusion : (K,) ring position at which the dead stub was overgrown.
    whorl : (K,) int32 whorl index of the branch, -1 for a scattered one.
    ring_radii : (n + 1,) the growth field's ring radii (years -> m).
    R : float, the log's mean radius, m.
    length : float, m.
    params : KnotParams
    """

    z0: np.ndarray
    azimuth: np.ndarray
    diameter: np.ndarray
    angle: np.ndarray
    death: np.ndarray
    occlusion: np.ndarray
    whorl: np.ndarray
    ring_radii: np.ndarray
    R: float
    length: float
    params: KnotParams

    def __len__(self) -> int:
        return len(self.z0)

    def radius_of_years(self, t) -> np.ndarray:
        """Ring-coordinate radius, m, of ring position t (years from the pith);
        beyond the bark (the years the log did not live to see) at the mean width
        of its last five rings."""
        n = len(self.ring_radii) - 1
        t = np.asarray(t, float)
        last = (self.ring_radii[-1] - self.ring_radii[max(n - 5, 0)]) / min(5, n)
        return np.where(t > n, self.ring_radii[-1] + (t - n) * last,
                        np.interp(t, np.arange(n + 1), self.ring_radii))

    @property
    def death_r(self) -> np.ndarray:
        return self.radius_of_years(self.death)

    @property
    def occlusion_r(self) -> np.ndarray:
        return self.radius_of_years(self.occlusion)

    def knot_radius(self, b: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Radius, m, of knot b where its axis lies at ring radius s: growing
        linearly from 0 at the pith to ``diameter / 2`` at the death ring, then
        constant (a dead branch does not thicken)."""
        dr = np.maximum(self.death_r[b], 1e-9)
        return 0.5 * self.diameter[b] * np.clip(s / dr, 0.0, 1.0)

    def locate(self, r: np.ndarray, phi: np.ndarray, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For points of ring coordinates (r, phi) at axial position z (scalar or
        array): ``(knot, dead, along)``, the branch each lies in (-1: clear wood;
        the nearest axis wins where two overlap), whether that part of it is dead
        (encased), and the ring radius of its axis point (m)."""
        r = np.asarray(r, float)
        phi = np.asarray(phi, float)
        z = np.broadcast_to(np.asarray(z, float), r.shape)
        knot = np.full(r.shape, -1, np.int32)
        dead = np.zeros(r.shape, bool)
        along = np.zeros(r.shape)
        best = np.full(r.shape, np.inf)
        dr, occ = self.death_r, self.occlusion_r
        for b in range(len(self)):
            a = self.angle[b]
            sa, ca = np.sin(a), np.cos(a)
            reach = 0.5 * self.diameter[b] / max(sa, 0.2) + 1e-3
            # the axis's height at ring radius r is z0 + r cot(a): only points near it
            near = np.abs(z - (self.z0[b] + r * ca / max(sa, 1e-6))) < reach + 0.5 * self.diameter[b]
            if not near.any():
                continue
            idx = np.flatnonzero(near.ravel())
            rr, pp, zz = r.ravel()[idx], phi.ravel()[idx], z.ravel()[idx]
            d = np.mod(pp - self.azimuth[b] + np.pi, 2 * np.pi) - np.pi
            x, y, h = rr * np.cos(d), rr * np.sin(d), zz - self.z0[b]
            t = np.maximum(x * sa + h * ca, 0.0)  # distance along the axis
            s = t * sa  # the axis point's radius from the pith
            dist = np.sqrt((x - t * sa) ** 2 + y ** 2 + (h - t * ca) ** 2)
            rad = self.knot_radius(np.full(len(idx), b), s)
            inside = (dist < rad) & (s < occ[b]) & (x > 0)
            closer = inside & (dist < best.ravel()[idx])
            sel = idx[closer]
            knot.ravel()[sel] = b
            dead.ravel()[sel] = s[closer] >= dr[b]
            along.ravel()[sel] = s[closer]
            best.ravel()[sel] = dist[closer]
        return knot, dead, along

    def surface_ovals(self, R_surface: float | None = None) -> list[dict]:
        """Where each branch meets the log's side (ring radius ``R_surface``,
        default the outline's): one dict per knot that reaches it (not overgrown),
        ``knot``, ``z`` (centre, m), ``phi`` (centre angle), ``half_z`` and
        ``half_t`` (semi-axes along the log and round it, m), ``dead``,
        ``diameter``. The cone meets the cylinder at the insertion angle, so the
        oval is ``rad / sin(a)`` long and ``rad`` wide."""
        R = self.R if R_surface is None else float(R_surface)
        out = []
        occ, dr = self.occlusion_r, self.death_r
        for b in range(len(self)):
            if occ[b] <= R:
                continue
            a = self.angle[b]
            rad = float(self.knot_radius(np.array([b]), np.array([R]))[0])
            out.append({"knot": b, "z": float(self.z0[b] + R / np.tan(a)), "phi": float(self.azimuth[b]),
                        "half_z": rad / np.sin(a), "half_t": rad, "dead": bool(R >= dr[b]),
                        "diameter": float(self.diameter[b])})
        return out


def knot_field(params: KnotParams | None, ring_radii: np.ndarray, length: float, seed: int) -> KnotField:
    """The seeded :class:`KnotField` of a log ``length`` m long whose rings have
    the radii ``ring_radii`` (:attr:`.growth.GrowthField.ring_radii`); no
    branches when ``params`` is None. Branches whose axis would reach the side
    beyond the ends are kept when their cone crosses the log (a knot can enter
    through an end face)."""
    ring_radii = np.asarray(ring_radii, float)
    R = float(ring_radii[-1])
    L = float(length)
    empty = np.zeros(0)
    if params is None:
        return KnotField(empty, empty, empty, empty, empty, empty, np.zeros(0, np.int32),
                         ring_radii, R, L, params)
    rng_w, rng_s, rng_b = (np.random.default_rng(s) for s in
                           np.random.SeedSequence([int(seed), 0x4B4E]).spawn(3))
    a_mean = params.insertion_angle
    # every branch whose knot could cross the log: origins from below the -X end by
    # the rise of an axis over the radius, to the +X end
    rise = R / np.tan(a_mean) + params.diameter * 2
    z_lo, z_hi = -rise - 0.1 * R, L + 0.1 * R
    z0, whorl = [], []
    if params.arrangement == "whorl" and params.whorl_spacing > 0:
        # whorl heights: a year's height growth apart, +-20 % year to year
        z = z_lo + rng_w.uniform(0.0, params.whorl_spacing)
        k = 0
        while z < z_hi:
            n = max(1, int(rng_w.poisson(params.branches_per_whorl)))
            z0 += [z] * n
            whorl += [k] * n
            k += 1
            z += params.whorl_spacing * rng_w.uniform(0.8, 1.2)
    n_sc = int(rng_s.poisson(max(params.scattered_per_m, 0.0) * (z_hi - z_lo)))
    z_sc = np.sort(rng_s.uniform(z_lo, z_hi, n_sc))
    z0 = np.concatenate([np.asarray(z0, float), z_sc])
    whorl = np.concatenate([np.asarray(whorl, np.int32), np.full(n_sc, -1, np.int32)])
    K = len(z0)
    # azimuths: a whorl's branches evenly round the stem with a jitter, a random
    # start per whorl; scattered ones uniform
    az = rng_b.uniform(0, 2 * np.pi, K)
    for w in np.unique(whorl[whorl >= 0]):
        m = np.flatnonzero(whorl == w)
        az[m] = az[m[0]] + 2 * np.pi * np.arange(len(m)) / len(m) + rng_b.normal(0, 0.25, len(m))
    az = np.mod(az, 2 * np.pi)
    s = np.sqrt(np.log1p(params.diameter_cv ** 2))
    diam = params.diameter * np.exp(s * rng_b.standard_normal(K) - 0.5 * s * s)
    ang = np.clip(a_mean + rng_b.normal(0, np.radians(6.0), K), np.radians(25), np.radians(89))
    n_years = len(ring_radii) - 1
    life = params.life_years * rng_b.uniform(0.6, 1.4, K)
    occl = life + params.occlusion_years * rng_b.uniform(0.5, 1.5, K)
    return KnotField(z0=z0, azimuth=az, diameter=diam, angle=ang,
                     death=np.minimum(life, n_years + 1e3), occlusion=occl, whorl=whorl,
                     ring_radii=ring_radii, R=R, length=L, params=params)


def knot_field_for(spec, ring_radii: np.ndarray) -> KnotField:
    """The :class:`KnotField` of a :class:`~woodgen.spec.Spec` (its species' branching
    with the spec's knot fields, its length and seed) on rings ``ring_radii``."""
    return knot_field(knot_params(spec.species, spec), ring_radii, spec.length, spec.seed)


# --- branch stubs -------------------------------------------------------------------

# ``spec.branch_stubs``: 'species' (the ``[branch_stubs]`` table of its file) or 'off'
# (woodgen.spec.STUB_MODES).


@dataclass(frozen=True)
class StubParams:
    """How the branches of a species were cut or broke off where they leave the
    log's side (SI units): a knot reaching the side keeps a stub of its branch
    with chance ``*_chance``, standing ``*_length`` proud of the wood (mean;
    uniform +-50 % round it). Sound knots (live branches at felling) were
    limbed: short stubs, cut flush with the side. Dead knots carry the dead
    branch's broken stub: longer, jagged, shortened as the stem's rings close
    over it (to 0 at the occlusion ring). ``length`` set: every knot reaching
    the side has a stub of that length (a log's override)."""

    sound_chance: float
    sound_length: float
    dead_chance: float
    dead_length: float
    length: float | None = None


def stub_params(species_key: str, spec=None) -> StubParams | None:
    """The species' :class:`StubParams` with a spec's ``branch_stubs`` ('off':
    None) and ``branch_stub_length`` (m, every knot on the side gets a stub that
    long) applied."""
    from ..species import load_stubs

    if spec is not None and getattr(spec, "branch_stubs", "species") == "off":
        return None
    k = load_stubs(species_key)
    length = getattr(spec, "branch_stub_length", None) if spec is not None else None
    return StubParams(sound_chance=k["sound_chance"], sound_length=k["sound_length"],
                      dead_chance=k["dead_chance"], dead_length=k["dead_length"],
                      length=None if length is None else float(length))


def branch_stubs(field: KnotField, params: StubParams | None, seed: int) -> list[dict]:
    """The branch stubs standing proud of the side: one dict per knot that keeps
    one (:meth:`KnotField.surface_ovals`' keys, plus ``angle``, the insertion
    angle, radians, ``length``, m above the
    wood surface, and ``jag``, 0 for a cut stub, up to 1 for a broken one; the
    draw is seeded per knot, so a knot keeps its stub whatever the others do)."""
    if params is None or len(field) == 0:
        return []
    out = []
    occ, dr = field.occlusion_r, field.death_r
    R = field.R
    for ov in field.surface_ovals():
        b = ov["knot"]
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5354, int(b)]))
        p, f = rng.uniform(), rng.uniform(0.5, 1.5)
        if params.length is not None:
            length, keep = params.length, True
        elif ov["dead"]:
            # the stub shortens as the rings close over it: to 0 at the occlusion ring
            left = np.clip((occ[b] - R) / max(occ[b] - dr[b], 1e-9), 0.0, 1.0)
            length, keep = params.dead_length * f * min(1.0, 2.0 * left), p < params.dead_chance
        else:
            length, keep = params.sound_length * f, p < params.sound_chance
        if keep and length >= 1e-3:
            out.append({**ov, "angle": float(field.angle[b]), "length": float(length), "jag": float(rng.uniform(0.6, 1.0)) if ov["dead"] else 0.0})
    return out
