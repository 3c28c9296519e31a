"""Age-dependent colour of every surface point, in CIELAB.

Weathering outdoors first yellows and darkens fresh wood (photo-oxidation of
lignin, days to weeks), then turns it silver-grey as UV breaks lignin down and
rain washes the fragments out (months to a couple of years; Williams, "Weathering
of wood", Handbook of Wood Chemistry 2005; Wood Handbook FPL-GTR-190 ch. 16).
Each point's colour depends on how long it has been exposed:

    tau     = t - t_exposed                       (years)
    f_grey  = 1 - exp(-tau / (tau_g * k_surface)) (0 fresh .. 1 fully grey)
    f_yell  = 1 - exp(-tau / (0.1 tau_g))
    Lab(t)  = (1 - f_grey) (Lab_fresh + f_yell dLab_yellow) + f_grey Lab_grey

``tau_g`` is the species' greying time; ``k_surface`` is 1 on the side, 0.5 on
end grain (end grain weathers about twice as fast: open cell lumens take up water
and wash out faster) and 1.5 inside cracks (sheltered). Crack walls are exposed
from the Section their crack opened, so young cracks show fresh wood against grey.

Over years the grey does not stay: dirt and surface moulds darken it
(``f_dark = 1 - exp(-tau / tau_d)``, ``tau_d`` the species' darkening time),
faster underneath where the log stays damp and slower on top, which sun and rain
keep silver; earlywood erodes faster than latewood (``species.erosion_rate``),
so the grain stands out in relief and roughness (:func:`roughness`). The
model's numba kernels (:mod:`._colour_kernels`) are its one implementation: the
functions here call them per point (:func:`vertex_colours` per vertex for
``displayColor``), the texture baker (:mod:`woodgen.appearance.textures`) per
texel. Its parameters are :data:`woodgen.appearance.params.MODEL`.

Fresh colour: sapwood or heartwood base, banded by earlywood/latewood on end
grain and crack walls (the side shows the outermost ring's tone).
"""

from __future__ import annotations

import numpy as np

from .params import MODEL, SpeciesFigures


def hex_to_srgb(h: str) -> np.ndarray:
    """'#RRGGBB' -> (3,) sRGB in 0..1."""
    return np.array([int(h[i:i + 2], 16) for i in (1, 3, 5)], dtype=float) / 255.0


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB 0..1 -> linear sRGB (the sRGB transfer curve, inverted)."""
    c = np.asarray(c, dtype=float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear sRGB -> sRGB 0..1 (clipped; the sRGB transfer curve)."""
    c = np.clip(np.asarray(c, dtype=float), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _f(t):
    return np.where(t > (6 / 29) ** 3, np.cbrt(t), t / (3 * (6 / 29) ** 2) + 4 / 29)


def srgb_to_lab(c: np.ndarray) -> np.ndarray:
    """sRGB (..., 3) in 0..1 -> CIELAB (D65)."""
    cs = MODEL.colour_space
    xyz = srgb_to_linear(c) @ np.array(cs.rgb_to_xyz).T / np.array(cs.white)
    fx, fy, fz = (_f(xyz[..., k]) for k in range(3))
    return np.stack([116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz)], axis=-1)


def lab_to_linear(lab: np.ndarray) -> np.ndarray:
    """CIELAB (..., 3) -> linear sRGB (..., 3), clipped to 0..1."""
    from ._colour_kernels import lab_to_linear_loop

    lab = np.asarray(lab, np.float64)
    flat = np.ascontiguousarray(lab.reshape(-1, 3))
    out = np.empty_like(flat)
    lab_to_linear_loop(MODEL.colour_space, flat, out)
    return out.reshape(lab.shape)


def species_figures(species) -> SpeciesFigures:
    """The species' figures the colour and texture kernels read: its fresh
    colours in CIELAB, latewood fraction, greying and darkening times, ring
    width and erosion rate."""
    lab = {k: tuple(float(v) for v in srgb_to_lab(hex_to_srgb(species.colours[k])))
           for k in ("sapwood", "heartwood", "earlywood", "latewood")}
    return SpeciesFigures(**lab, latewood_fraction=float(species.latewood_fraction),
                          greying_time=float(species.greying_time), darkening_time=float(species.darkening_time),
                          ring_width=float(species.ring_width), erosion_rate=float(species.erosion_rate))


def _vec(x, n, default):
    if x is None:
        return np.full(n, default, np.float64)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, np.float64), (n,)))


def _labels(label) -> np.ndarray:
    """Labels for the colour kernels: a knot's faces (woodgen.mesh.knot_faces) are
    side wood to them (the bake draws the knot itself, woodgen.appearance.knots)."""
    from ..mesh.labels import KNOT, SIDE

    lab = np.asarray(label, np.int64).reshape(-1)
    return np.ascontiguousarray(np.where(lab == KNOT, SIDE, lab))


def fresh_lab(species, radius_norm, ring_phase, heartwood, label, contrast=None) -> np.ndarray:
    """Fresh-wood CIELAB (V, 3) of each vertex.

    Sapwood or heartwood base, banded by earlywood/latewood (the side, grain
    along its surface, shows the bands at ``MODEL.rings.side_contrast``).

    Parameters
    ----------
    species : Species
    radius_norm, ring_phase, heartwood : (V,) arrays
        From the mesh (see :class:`woodgen.mesh.SectionMesh`).
    label : (V,) uint8
        Surface label (:mod:`woodgen.mesh.labels`).
    contrast : (V,) ring contrast 0..1, optional
        Blends the bands towards their mean (``_colour_kernels.latewood``).
    """
    from ._colour_kernels import fresh_loop

    lab_ = _labels(label)
    n = len(lab_)
    out = np.empty((n, 3))
    fresh_loop(species_figures(species), MODEL, lab_, _vec(heartwood, n, 0.0), _vec(ring_phase, n, 0.0),
               _vec(contrast, n, -1.0), out)
    return out


def weathered_lab(fresh: np.ndarray, exposure_years: np.ndarray, label: np.ndarray,
                  ring_phase: np.ndarray, species, up=None, contrast=None) -> np.ndarray:
    """CIELAB after ``exposure_years`` (V,) outdoors (<= 0: fresh).

    ``up`` (V,) is the surface normal's vertical component (+1 facing the sky);
    None treats every point as a vertical face.
    """
    from ._colour_kernels import weather_loop

    lab_ = _labels(label)
    n = len(lab_)
    out = np.empty((n, 3))
    weather_loop(species_figures(species), MODEL, np.ascontiguousarray(fresh, np.float64),
                 _vec(exposure_years, n, 0.0), lab_, _vec(ring_phase, n, 0.0), _vec(up, n, 0.0),
                 _vec(contrast, n, -1.0), out)
    return out


def roughness(label, exposure_years, ring_phase, species, up=None, contrast=None) -> np.ndarray:
    """Roughness 0..1 (UsdPreviewSurface / glTF): fresh sawn wood is semi-matte,
    weathered wood fibrous and matte; raised latewood stays a little smoother."""
    from ._colour_kernels import rough_loop

    lab_ = _labels(label)
    n = len(lab_)
    out = np.empty(n)
    rough_loop(species_figures(species), MODEL, lab_, _vec(exposure_years, n, 0.0), _vec(ring_phase, n, 0.0),
               _vec(up, n, 0.0), _vec(contrast, n, -1.0), out)
    return out


def vertex_colours(mesh, species, section_times: np.ndarray) -> np.ndarray:
    """Linear-sRGB colour (V, 3) float32 of every vertex of a SectionMesh.

    Side and end grain are exposed from felling (time 0); crack walls from the
    time of the Section their crack opened (``section_times[crack_section]``).
    ``section_times`` (S,) are the Sections' times in years.
    """
    from ..mesh.labels import BARK, SIDE

    label = np.asarray(mesh.vertex_label)
    isl = mesh.meta.get("island_label") if isinstance(getattr(mesh, "meta", None), dict) else None
    if isl is not None:  # a knot's corners on an end face are end grain (woodgen.mesh.knot_faces)
        from ..mesh.labels import END, KNOT

        label = np.where((label == KNOT) & (np.asarray(isl) == END), END, label).astype(mesh.vertex_label.dtype)
    bark = label == BARK
    if bark.any():  # bark: its species colour (woodgen.appearance.bark); the wood kernels know wood labels
        label = np.where(bark, SIDE, label).astype(mesh.vertex_label.dtype)
    t_exposed = np.zeros(len(label))
    cs = np.asarray(mesh.crack_section)
    crack = cs >= 0
    t_exposed[crack] = np.asarray(section_times)[cs[crack]]
    fresh = fresh_lab(species, mesh.radius_norm, mesh.ring_phase, mesh.heartwood, label)
    up = np.asarray(mesh.normals, float)[:, 1]
    lab = weathered_lab(fresh, mesh.time - t_exposed, label, mesh.ring_phase, species, up=up)
    out = lab_to_linear(lab).astype(np.float32)
    if bark.any():
        from ..species import load_bark

        out[bark] = srgb_to_linear(hex_to_srgb(load_bark(species.key)["colour"])).astype(np.float32)
    return out


def mean_lightness_chroma(linear_rgb: np.ndarray) -> tuple[float, float]:
    """Mean L* and mean chroma sqrt(a*^2 + b*^2) of linear-sRGB colours (for tests/reports)."""
    lab = srgb_to_lab(linear_to_srgb(linear_rgb))
    return float(lab[:, 0].mean()), float(np.hypot(lab[:, 1], lab[:, 2]).mean())


def section_times(result, meshes=None) -> np.ndarray:
    """Every simulated Section's time, years (the index of ``crack_section``); a
    hand-made result without states: the meshes' times."""
    states = getattr(result, "states", None)
    if states:
        return np.array([float(s.time) for s in states], dtype=float)
    return np.asarray(meshes.times, dtype=float)
