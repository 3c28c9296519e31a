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
so the grain stands out in relief and roughness (:func:`relief_depth`,
:func:`roughness`). The texture baker (:mod:`woodgen.appearance.textures`) evaluates the
same model per texel; :func:`vertex_colours` per vertex for ``displayColor``.

Fresh colour: sapwood or heartwood base, banded by earlywood/latewood on end
grain and crack walls (the side shows the outermost ring's tone).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Weathered grey, CIELAB (L* 55-65, a* about 1, b* 5-8: measured on weathered
#: softwoods, e.g. Sandberg 1999, Holzforschung 53).
GREY_LAB = np.array([60.0, 1.0, 6.5])
#: Latewood stays a little darker than earlywood when grey.
GREY_LATEWOOD_DL = -7.0
#: Early photo-yellowing shift of fresh wood (dL, da, db).
YELLOWING_LAB = np.array([-6.0, 2.0, 7.0])
#: Weathering-time factor by surface label: side, end grain, crack interior.
SURFACE_RATE = (1.0, 0.5, 1.5)
#: Later darkening, CIELAB: weathered grey darkened by dirt and surface moulds
#: (dark grey-brown, L* about 40), and the damp underside (darker, a greenish cast).
DARK_LAB = np.array([40.0, 1.0, 5.0])
DARK_DAMP_LAB = np.array([31.0, -1.5, 7.0])
#: Silver-grey of faces that look up (bleached by sun and washed by rain): dL*.
GREY_TOP_DL = 6.0
#: Darkening-time factor by surface label: end grain (open cell lumens take up
#: water and dirt) and crack interiors darken first.
DARKENING_RATE = (1.0, 0.55, 0.6)
#: Fraction of the fresh end grain's difference from sapwood (heartwood tone,
#: latewood bands) that weathered end grain keeps.
END_MEMORY = 0.35
#: Orientation: greying up to 1/(1 + 0.6) times faster on top, (1 + 1.5) times
#: slower underneath; darkening (1 + 0.5) times slower on top, (1 + 1.0) faster below.
UP_GREYING, UNDER_GREYING, UP_DARKENING, UNDER_DARKENING = 0.6, 1.5, 0.5, 1.0
#: Erosion of latewood relative to earlywood (Williams 2005: latewood erodes
#: several times more slowly).
LATEWOOD_EROSION = 0.35
#: Roughness of fresh wood by label (side, end grain, crack) and of weathered wood.
FRESH_ROUGHNESS = (0.55, 0.7, 0.8)
WEATHERED_ROUGHNESS = 0.92

_D65 = np.array([0.95047, 1.0, 1.08883])
_M_RGB2XYZ = np.array([[0.4124564, 0.3575761, 0.1804375],
                       [0.2126729, 0.7151522, 0.0721750],
                       [0.0193339, 0.1191920, 0.9503041]])
_M_XYZ2RGB = np.linalg.inv(_M_RGB2XYZ)


def hex_to_srgb(h: str) -> np.ndarray:
    """'#RRGGBB' -> (3,) sRGB in 0..1."""
    return np.array([int(h[i:i + 2], 16) for i in (1, 3, 5)], dtype=float) / 255.0


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(np.asarray(c, dtype=float), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _f(t):
    return np.where(t > (6 / 29) ** 3, np.cbrt(t), t / (3 * (6 / 29) ** 2) + 4 / 29)


def _finv(t):
    return np.where(t > 6 / 29, t ** 3, 3 * (6 / 29) ** 2 * (t - 4 / 29))


def srgb_to_lab(c: np.ndarray) -> np.ndarray:
    """sRGB (..., 3) in 0..1 -> CIELAB (D65)."""
    xyz = srgb_to_linear(c) @ _M_RGB2XYZ.T / _D65
    fx, fy, fz = (_f(xyz[..., k]) for k in range(3))
    return np.stack([116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz)], axis=-1)


def lab_to_linear(lab: np.ndarray) -> np.ndarray:
    """CIELAB (..., 3) -> linear sRGB (..., 3), clipped to 0..1."""
    fy = (lab[..., 0] + 16) / 116
    fx = fy + lab[..., 1] / 500
    fz = fy - lab[..., 2] / 200
    xyz = np.stack([_finv(fx), _finv(fy), _finv(fz)], axis=-1) * _D65
    return np.clip(xyz @ _M_XYZ2RGB.T, 0.0, 1.0)


def species_params(species) -> np.ndarray:
    """The species' figures the colour kernels read, one float64 vector:
    sapwood, heartwood, earlywood, latewood CIELAB (12), latewood fraction,
    greying time, darkening time (years)."""
    lab = [srgb_to_lab(hex_to_srgb(species.colours[k])) for k in ("sapwood", "heartwood", "earlywood", "latewood")]
    return np.concatenate(lab + [np.array([species.latewood_fraction, species.greying_time,
                                           species.darkening_time])]).astype(np.float64)


def _k():
    from . import _colour_kernels as K

    return K.fresh_loop, K.weather_loop, K.rough_loop, K.surface_loop


def _vec(x, n, default):
    if x is None:
        return np.full(n, default, np.float64)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, np.float64), (n,)))


def fresh_lab(species, radius_norm, ring_phase, heartwood, label, contrast=None) -> np.ndarray:
    """Fresh-wood CIELAB (V, 3) of each vertex.

    Sapwood or heartwood base, banded by earlywood/latewood (the side, grain
    along its surface, shows the bands at 0.35 of the contrast).

    Parameters
    ----------
    species : Species
    radius_norm, ring_phase, heartwood : (V,) arrays
        From the mesh (see :class:`woodgen.mesh.builder.SectionMesh`).
    label : (V,) uint8
        Surface label (0 side, 1 end grain, 2 crack).
    contrast : (V,) ring contrast 0..1 (:func:`ring_contrast`), optional
    """
    lab_ = np.ascontiguousarray(np.asarray(label, np.int64).reshape(-1))
    n = len(lab_)
    out = np.empty((n, 3))
    _k()[0](species_params(species), lab_, _vec(heartwood, n, 0.0), _vec(ring_phase, n, 0.0),
            _vec(contrast, n, -1.0), out)
    return out


def latewood_weight(ring_phase, species, contrast=None) -> np.ndarray:
    """0 in earlywood .. 1 in latewood: a smooth band at the end of each ring.

    ``contrast`` (0..1 per point, optional) blends towards the ring's mean
    weight: a texel wider than a fraction of a ring must show the rings' average,
    not an aliased sample of them (see :func:`ring_contrast`)."""
    lwf = species.latewood_fraction
    w = np.clip((np.asarray(ring_phase, float) - (1 - 1.3 * lwf)) / (0.5 * lwf), 0, 1)
    if contrast is None:
        return w
    mean = 0.55 * lwf  # the band's mean over a ring: 1.3 lwf of ramp-and-plateau
    return mean + np.asarray(contrast, float) * (w - mean)


def ring_contrast(texel_m, ring_width) -> np.ndarray:
    """Band-limiting factor of the ring pattern for a footprint of ``texel_m`` (m):
    1 when a ring spans many texels, falling as exp(-(2.5 texel / ring)^2) so the
    rings fade out before they alias (the texture baker's kernel uses the same)."""
    d = np.asarray(texel_m, float) / max(float(ring_width), 1e-9)
    return np.exp(-(2.5 * d) ** 2)


def weathering_fractions(exposure_years, label, species, up=None):
    """(f_yellow, f_grey, f_dark) of each point, 0..1 (the kernels' formula, in numpy).

    Greying (months) is faster on faces looking up, which take the most light and
    rain, and slower underneath; the later darkening by dirt and surface moulds
    (years, ``species.darkening_time``) is faster underneath, where the wood stays
    damp, and slower on top, which rain washes.
    """
    tau = np.maximum(np.asarray(exposure_years, float), 0.0)
    lab_ = np.asarray(label, int)
    up = np.zeros(len(tau)) if up is None else np.clip(np.asarray(up, float), -1.0, 1.0)
    top, under = np.maximum(up, 0.0), np.maximum(-up, 0.0)
    tg = species.greying_time * np.asarray(SURFACE_RATE)[lab_] / (1.0 + UP_GREYING * top) * (1.0 + UNDER_GREYING * under)
    td = species.darkening_time * np.asarray(DARKENING_RATE)[lab_] * (1.0 + UP_DARKENING * top) / (1.0 + UNDER_DARKENING * under)
    return (1 - np.exp(-tau / (0.1 * tg)), 1 - np.exp(-tau / tg), 1 - np.exp(-tau / td))


def weathered_lab(fresh: np.ndarray, exposure_years: np.ndarray, label: np.ndarray,
                  ring_phase: np.ndarray, species, up=None, contrast=None) -> np.ndarray:
    """CIELAB after ``exposure_years`` (V,) outdoors (<= 0: fresh).

    ``up`` (V,) is the surface normal's vertical component (+1 facing the sky);
    None treats every point as a vertical face.
    """
    lab_ = np.ascontiguousarray(np.asarray(label, np.int64).reshape(-1))
    n = len(lab_)
    out = np.empty((n, 3))
    _k()[1](species_params(species), np.ascontiguousarray(fresh, np.float64), _vec(exposure_years, n, 0.0),
            lab_, _vec(ring_phase, n, 0.0), _vec(up, n, 0.0), _vec(contrast, n, -1.0), out)
    return out


def surface(species, label, heartwood, ring_phase, exposure_years, up=None, contrast=None):
    """(CIELAB (V, 3), roughness (V,)) of points in one pass: fresh colour,
    weathered by ``exposure_years``, and roughness (the texture baker's call)."""
    lab_ = np.ascontiguousarray(np.asarray(label, np.int64).reshape(-1))
    n = len(lab_)
    lab = np.empty((n, 3))
    r = np.empty(n)
    _k()[3](species_params(species), lab_, _vec(heartwood, n, 0.0), _vec(ring_phase, n, 0.0),
            _vec(exposure_years, n, 0.0), _vec(up, n, 0.0), _vec(contrast, n, -1.0), lab, r)
    return lab, r


def relief_depth(exposure_years, species) -> np.ndarray:
    """Depth, m, by which weathering has lowered earlywood below latewood: the
    surface erodes at ``species.erosion_rate`` and latewood, denser, at
    :data:`LATEWOOD_EROSION` of that rate, so the grain stands out more every year."""
    tau = np.maximum(np.asarray(exposure_years, float), 0.0)
    return species.erosion_rate * tau * (1.0 - LATEWOOD_EROSION)


def roughness(label, exposure_years, ring_phase, species, up=None, contrast=None) -> np.ndarray:
    """Roughness 0..1 (UsdPreviewSurface / glTF): fresh sawn wood is semi-matte,
    weathered wood fibrous and matte; raised latewood stays a little smoother."""
    lab_ = np.ascontiguousarray(np.asarray(label, np.int64).reshape(-1))
    n = len(lab_)
    out = np.empty(n)
    _k()[2](species_params(species), lab_, _vec(exposure_years, n, 0.0), _vec(ring_phase, n, 0.0),
            _vec(up, n, 0.0), _vec(contrast, n, -1.0), out)
    return out


def vertex_colours(mesh, species, section_times: np.ndarray) -> np.ndarray:
    """Linear-sRGB colour (V, 3) float32 of every vertex of a SectionMesh.

    Side and end grain are exposed from felling (time 0); crack walls from the
    time of the Section their crack opened (``section_times[crack_section]``).
    ``section_times`` (S,) are the Sections' times in years.
    """
    label = mesh.vertex_label
    t_exposed = np.zeros(len(label))
    cs = np.asarray(mesh.crack_section)
    crack = cs >= 0
    t_exposed[crack] = np.asarray(section_times)[cs[crack]]
    fresh = fresh_lab(species, mesh.radius_norm, mesh.ring_phase, mesh.heartwood, label)
    up = np.asarray(mesh.normals, float)[:, 1]
    lab = weathered_lab(fresh, mesh.time - t_exposed, label, mesh.ring_phase, species, up=up)
    return lab_to_linear(lab).astype(np.float32)


def mean_lightness_chroma(linear_rgb: np.ndarray) -> tuple[float, float]:
    """Mean L* and mean chroma sqrt(a*^2 + b*^2) of linear-sRGB colours (for tests/reports)."""
    lab = srgb_to_lab(linear_to_srgb(linear_rgb))
    return float(lab[:, 0].mean()), float(np.hypot(lab[:, 1], lab[:, 2]).mean())


# --------------------------------------------------------------------------
# the stage: the look of a mesh sequence, as the exporters need it


@dataclass
class Look:
    """The appearance stage's output for one :class:`~woodgen.mesh.builder.MeshSequence`:
    baked texture sets and vertex colours, computed once and shared by every
    exporter (a USD and a GLB of one run use the same last-Section set)."""

    textured: bool
    textures: dict = field(default_factory=dict)  # (mesh index, size) -> textures.TextureSet
    colours: dict = field(default_factory=dict)  # mesh index -> (V, 3) float32 linear sRGB


@dataclass(frozen=True)
class LookRequest:
    """What one exporter needs of the look: the texture sets ((mesh index, size)
    pairs) and the meshes whose vertex colours it writes."""

    textures: frozenset = frozenset()
    colours: frozenset = frozenset()

    def __or__(self, other: "LookRequest") -> "LookRequest":
        return LookRequest(self.textures | other.textures, self.colours | other.colours)


def section_times(result, meshes=None) -> np.ndarray:
    """Every simulated Section's time, years (the index of ``crack_section``); a
    hand-made result without states: the meshes' times."""
    states = getattr(result, "states", None)
    if states:
        return np.array([float(s.time) for s in states], dtype=float)
    return np.asarray(meshes.times, dtype=float)


def look(result, meshes, spec, request: LookRequest) -> Look:
    """The appearance stage: bake the requested texture sets (when the meshes
    carry what the baker needs) and vertex colours."""
    from . import textures as tx

    out = Look(textured=tx.can_bake(meshes, result))
    species = spec.resolved_species()
    times = section_times(result, meshes)
    for i in sorted(request.colours):
        out.colours[i] = vertex_colours(meshes.meshes[i], species, times)
    if request.textures and out.textured:
        out.textures.update(tx.bake_sets(result, meshes, spec, request.textures))
    return out
