"""Knots in the baked textures: the ovals on the side and the knots the end faces cut.

The log's branches (:class:`woodgen.simulation.knots.KnotField`, on the lattice)
say where each knot meets the side (:meth:`~woodgen.simulation.knots.KnotField.surface_ovals`)
and which end-face points lie in a knot (:meth:`~woodgen.simulation.knots.KnotField.locate`
at the simulated section, which both end faces show). :func:`apply` works on the
shaded maps after the colour kernels, as :func:`woodgen.appearance.end_grain.apply`
does, so the knot inherits the surface's greying (a factor on linear RGB):

* **colour**: knotwood is denser and resinous, darker and redder than the stem's
  wood (Boutelje 1966, Svensk Papperstidning 69:1-10; Hoadley 1990, Understanding
  Wood); a dead (encased) knot darker still, ringed by a dark band of the bark
  that encased it (Wood Handbook FPL-GTR-190 ch. 5, "encased knots");
* **the branch's own rings**: concentric bands round the knot's centre, band-
  limited as the end grain's (they fade before they alias);
* **checks**: knots check radially as they dry (Wood Handbook ch. 4-5: "checked
  knots"; knotwood shrinks more along the branch than the stem's wood does): a few
  seeded radial checks per knot, opening with age (darker, grooved);
* **the grain's turn round the knot**: a faint darker halo where the stem's fibres
  wander round it;
* **roughness and relief**: smoother (resin) and, weathered, standing proud of the
  side (dense knotwood erodes more slowly).

Figures are woodgen's estimates for the look, not measurements.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..mesh.labels import END, SIDE
from .params import A_LABEL, A_S, A_X


class KnotLook(NamedTuple):
    """The knots' look (estimates)."""

    #: Linear-RGB factor of a sound knot's wood (redder, a little darker: at 0.42 /
    #: 0.30 / 0.21 a 2 cm knot read as a dark dot at 400 px; woodgen estimate).
    sound: tuple = (0.72, 0.50, 0.34)
    #: Linear-RGB factor of a sound knot's thin dark edge (the grain turning in
    #: round it), and its width over the radius.
    sound_rim: tuple = (0.45, 0.34, 0.26)
    sound_rim_width: float = 0.1
    #: Linear-RGB factor of a dead knot's wood.
    dead: tuple = (0.28, 0.20, 0.15)
    #: Linear-RGB factor of the bark band round a dead knot, and its width over the radius.
    rim: tuple = (0.16, 0.13, 0.11)
    rim_width: float = 0.14
    #: Depth of the branch's ring bands (a factor 1 - depth on the latewood).
    ring_depth: float = 0.35
    #: Mean ring width of a branch, m.
    ring_width: float = 1.0e-3
    #: Radial checks per knot (2..max), their width at full opening (m) and the years to open.
    checks: int = 4
    check_width: float = 0.7e-3
    check_years: float = 1.5
    #: Halo of the grain turning round the knot: its factor and its reach over the radius.
    halo: float = 0.8
    halo_reach: float = 2.0
    #: Roughness of knotwood less the surface's (0..1 of the 8-bit range).
    roughness: float = -0.12
    #: Knotwood's height above the weathered side per m of the side's erosion.
    proud: float = 0.5


LOOK = KnotLook()


def apply(mesh, lattice, img: np.ndarray, texel_m: np.ndarray, rgb8: np.ndarray, rough8: np.ndarray,
          height: np.ndarray, srgb8: np.ndarray, years: float, erosion_rate: float, seed: int,
          end_xy=None, look: KnotLook = LOOK) -> None:
    """The knots on the shaded maps of one bake, in place (module docstring).
    ``img``: the raster's attributes; ``end_xy``: (rows, cols, green xy) of the
    end-face texels (:func:`woodgen.appearance.textures._end_growth`'s), or None."""
    kf = getattr(lattice, "knots", None)
    if kf is None or len(kf) == 0:
        return
    from .colour import srgb_to_linear

    lin_of = srgb_to_linear(np.arange(256) / 255.0)
    _side(mesh, lattice, kf, img, texel_m, rgb8, rough8, height, srgb8, lin_of, years, erosion_rate,
          seed, look)
    if end_xy is not None and lattice.growth is not None:
        _end(lattice, kf, end_xy, rgb8, rough8, srgb8, lin_of, look)


def _side_angles(mesh, lattice):
    """Ring-coordinate angle as a function of the side's arc fraction u (the outline
    is resampled evenly by arc length from boundary node 0): a table to interpolate."""
    outline = np.asarray(mesh.meta["outline"], float)
    phi = lattice.growth.from_xy(outline)[1]
    u = np.arange(len(outline) + 1) / len(outline)
    phi = np.unwrap(np.concatenate([phi, phi[:1]]))
    return u, phi


def _side(mesh, lattice, kf, img, texel_m, rgb8, rough8, height, srgb8, lin_of, years, erosion_rate,
          seed, look):
    ovals = kf.surface_ovals()
    if not ovals or lattice.growth is None:
        return
    lab = np.rint(img[..., A_LABEL])
    rr, cc = np.nonzero(lab == SIDE)
    if len(rr) == 0:
        return
    L = float(mesh.meta["length"])
    s = img[rr, cc, A_S].astype(float)
    z = img[rr, cc, A_X].astype(float) + 0.5 * L
    u_tab, phi_tab = _side_angles(mesh, lattice)
    phi = np.interp(np.clip(s, 0.0, 1.0), u_tab, phi_tab)
    R = float(lattice.outer_radius)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x4B4F]))
    grow = min(1.0, float(years) / look.check_years)
    for ov in ovals:
        reach = look.halo_reach
        near = np.abs(z - ov["z"]) < reach * ov["half_z"]
        n_chk = int(rng.integers(2, look.checks + 1))
        chk_ang = rng.uniform(0, 2 * np.pi, n_chk)
        chk_len = rng.uniform(0.5, 1.0, n_chk)
        if not near.any():
            continue
        k = np.flatnonzero(near)
        dt = (np.mod(phi[k] - ov["phi"] + np.pi, 2 * np.pi) - np.pi) * R
        dz = z[k] - ov["z"]
        rho = np.sqrt((dt / ov["half_t"]) ** 2 + (dz / ov["half_z"]) ** 2)
        sel = rho < reach
        if not sel.any():
            continue
        k, dt, dz, rho = k[sel], dt[sel], dz[sel], rho[sel]
        r_, c_ = rr[k], cc[k]
        lin = lin_of[rgb8[r_, c_]]
        inside = rho < 1.0
        fac = np.ones((len(k), 3))
        # halo: the grain turning round the knot
        h = (~inside)
        fac[h] *= 1.0 - (1.0 - look.halo) * (1.0 - (rho[h] - 1.0) / (reach - 1.0))[:, None]
        base = np.asarray(look.dead if ov["dead"] else look.sound)
        fac[inside] *= base
        # the branch's rings, band-limited over the texel
        rad_m = rho * ov["half_t"]
        tx = texel_m[r_, c_]
        con = np.exp(-(2.0 * tx / look.ring_width) ** 2)
        band = 0.5 * (1.0 + np.cos(2 * np.pi * rad_m / look.ring_width))
        fac[inside] *= (1.0 - look.ring_depth * con[inside] * band[inside])[:, None]
        if ov["dead"]:
            rim = inside & (rho > 1.0 - look.rim_width)
            fac[rim] = np.asarray(look.rim)
        else:
            rim = inside & (rho > 1.0 - look.sound_rim_width)
            fac[rim] = np.asarray(look.sound_rim)
        # radial checks, opening with age
        ang = np.arctan2(dz / ov["half_z"], dt / ov["half_t"])
        groove = np.zeros(len(k))
        if grow > 0:
            for a, ln in zip(chk_ang, chk_len):
                da = np.abs(np.mod(ang - a + np.pi, 2 * np.pi) - np.pi)
                w = grow * look.check_width * (0.3 + 0.7 * rho)
                on = inside & (rho < ln) & (da * np.maximum(rad_m, 1e-6) < 0.5 * np.maximum(w, tx))
                groove = np.maximum(groove, on * np.minimum(1.0, w / np.maximum(tx, 1e-9)))
        fac *= (1.0 - 0.75 * groove)[:, None]
        out = np.clip(lin * fac, 0.0, 1.0)
        rgb8[r_, c_] = srgb8[np.rint(out * (len(srgb8) - 1)).astype(np.int64)]
        rough = rough8[r_, c_].astype(float) + 255.0 * look.roughness * inside
        rough8[r_, c_] = np.clip(np.rint(rough), 0, 255).astype(np.uint8)
        height[r_, c_] += inside * look.proud * float(erosion_rate) * float(years) - groove * 0.5e-3


def _end(lattice, kf, end_xy, rgb8, rough8, srgb8, lin_of, look):
    """End texels inside a knot where it crosses the simulated section."""
    from ..simulation.knots import SECTION_Z

    rows, cols, xy = end_xy
    if len(rows) == 0:
        return
    r, phi = lattice.growth.from_xy(xy)
    knot, dead, _ = kf.locate(r, phi, SECTION_Z)
    sel = knot >= 0
    if not sel.any():
        return
    r_, c_ = rows[sel], cols[sel]
    fac = np.where(dead[sel][:, None], np.asarray(look.dead), np.asarray(look.sound))
    out = np.clip(lin_of[rgb8[r_, c_]] * fac, 0.0, 1.0)
    rgb8[r_, c_] = srgb8[np.rint(out * (len(srgb8) - 1)).astype(np.int64)]
    rough = rough8[r_, c_].astype(float) + 255.0 * look.roughness
    rough8[r_, c_] = np.clip(np.rint(rough), 0, 255).astype(np.uint8)

