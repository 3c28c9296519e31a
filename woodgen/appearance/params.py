"""The appearance model's parameters: one frozen :class:`Model` of parameter
blocks, and the species' figures the kernels read (:class:`SpeciesFigures`).

This module sits below everything else in :mod:`woodgen.appearance`: the colour
model (:mod:`.colour`), the texture baker (:mod:`.textures`) and their numba
kernels all read their constants from here, and the kernels receive the blocks
as arguments, reading each figure by name. Every block is a ``NamedTuple`` of
floats, ints and tuples of floats, which numba passes to a kernel as it is.
A figure's value is read when a kernel runs, never compiled in, so changing one
needs no recompilation; renaming or removing a block's class leaves numba's
on-disk cache of the kernels (``__pycache__/*.nbi``) naming a class that is
gone: delete those files then.

Sources of the figures: weathered grey CIELAB measured on weathered softwoods
(Sandberg 1999, Holzforschung 53); weathering, erosion and checking of wood
outdoors: Williams, "Weathering of wood", Handbook of Wood Chemistry 2005; Wood
Handbook FPL-GTR-190 ch. 16; Feist & Hon 1984. Figures not measured there are
estimates, said so below.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

_RGB_TO_XYZ = ((0.4124564, 0.3575761, 0.1804375),
               (0.2126729, 0.7151522, 0.0721750),
               (0.0193339, 0.1191920, 0.9503041))


class ColourSpace(NamedTuple):
    """sRGB primaries and the D65 white point of CIELAB."""

    #: D65 reference white, XYZ.
    white: tuple = (0.95047, 1.0, 1.08883)
    #: Linear sRGB -> XYZ, and its inverse.
    rgb_to_xyz: tuple = _RGB_TO_XYZ
    xyz_to_rgb: tuple = tuple(tuple(float(v) for v in row) for row in np.linalg.inv(np.array(_RGB_TO_XYZ)))


class Rings(NamedTuple):
    """The growth rings' earlywood/latewood bands."""

    #: The side, grain along its surface, shows the bands at this fraction of
    #: their contrast on end grain.
    side_contrast: float = 0.35
    #: Band limit of the ring pattern: contrast exp(-(falloff texel / ring)^2), so
    #: the rings fade out before a texel grows wide enough to alias them.
    falloff: float = 2.5


class Weathering(NamedTuple):
    """Yellowing, greying and later darkening of exposed wood, CIELAB."""

    #: Weathered grey (L* 55-65, a* about 1, b* 5-8).
    grey: tuple = (60.0, 1.0, 6.5)
    #: Latewood stays this much darker (dL*) than earlywood when grey.
    grey_latewood_dl: float = -7.0
    #: Silver-grey of faces that look up (bleached by sun, washed by rain): dL*.
    grey_top_dl: float = 6.0
    #: Early photo-yellowing shift of fresh wood (dL*, da*, db*), and its time
    #: as a fraction of the greying time.
    yellowing: tuple = (-6.0, 2.0, 7.0)
    yellowing_time: float = 0.1
    #: Later darkening: grey darkened by dirt and surface moulds (dark
    #: grey-brown), and the damp underside's (darker, a greenish cast).
    dark: tuple = (40.0, 1.0, 5.0)
    dark_damp: tuple = (31.0, -1.5, 7.0)
    #: Greying-time factor by surface label (side, end grain, crack): end grain
    #: weathers about twice as fast (open cell lumens take up water and wash
    #: out), cracks are sheltered.
    greying_rate: tuple = (1.0, 0.5, 1.5)
    #: Darkening-time factor by surface label: end grain and cracks darken first.
    darkening_rate: tuple = (1.0, 0.55, 0.6)
    #: Fraction of the fresh end grain's difference from sapwood (heartwood tone,
    #: latewood bands) that weathered end grain keeps.
    end_memory: float = 0.35
    #: Orientation: greying up to 1/(1 + up_greying) times faster on top and
    #: (1 + under_greying) times slower underneath; darkening (1 + up_darkening)
    #: times slower on top and (1 + under_darkening) times faster below.
    up_greying: float = 0.6
    under_greying: float = 1.5
    up_darkening: float = 0.5
    under_darkening: float = 1.0


class Roughness(NamedTuple):
    """Roughness 0..1 (UsdPreviewSurface / glTF) of the surface."""

    #: Fresh wood by surface label (side, end grain, crack): semi-matte.
    fresh: tuple = (0.55, 0.7, 0.8)
    #: Weathered wood: fibrous and matte.
    weathered: float = 0.92
    #: Raised latewood of weathered wood stays this much smoother.
    latewood: float = 0.08
    #: Least roughness.
    least: float = 0.3


class Relief(NamedTuple):
    """Erosion of the surface: earlywood erodes at the species' rate, latewood,
    denser, at ``latewood_erosion`` of it (several times more slowly), so the
    grain stands out more every year."""

    latewood_erosion: float = 0.35


class Fibres(NamedTuple):
    """Seeded fibre streaks along the grain (side, crack walls) and a fine
    speckle on end grain, in colour, roughness and relief."""

    #: Streaks: noise scale (around, along the log; m) and octaves; dL* amplitude,
    #: growing by dl_per_year as fibres open up, for up to ``years``.
    streak_scale: tuple = (1.2e-3, 40e-3)
    streak_octaves: int = 4
    streak_dl: float = 3.0
    streak_dl_per_year: float = 0.4
    years: float = 10.0
    #: End-grain speckle: noise scale (m), octaves, dL* amplitude.
    speckle_scale: tuple = (0.35e-3, 0.35e-3)
    speckle_octaves: int = 2
    speckle_dl: float = 1.5
    #: Relief of fresh sawn or split wood, m; the share of it end grain shows;
    #: the share of the erosion depth that deepens the streaks.
    relief: float = 0.04e-3
    end_relief: float = 0.5
    eroded_relief: float = 0.5
    #: Roughness amplitude of the streaks.
    roughness: float = 0.04


class Mottle(NamedTuple):
    """Noise in lightness that grows with age: the side's broad weathering
    blotches (:data:`BLOTCHES`) and end grain's stains, where water and dirt soak
    in (:data:`STAINS`)."""

    #: Noise scale (around, along the log; m) and octaves.
    scale: tuple
    octaves: int
    #: dL* amplitude, growing by dl_per_year for up to ``years``.
    dl: float
    dl_per_year: float
    years: float


BLOTCHES = Mottle(scale=(60e-3, 150e-3), octaves=3, dl=2.0, dl_per_year=0.6, years=10.0)
STAINS = Mottle(scale=(25e-3, 25e-3), octaves=3, dl=1.0, dl_per_year=0.8, years=10.0)


class Checks(NamedTuple):
    """Weathering checks: the small checks along the grain that sun and rain open
    in the side within a few years, besides the drying checks the simulation
    makes. Estimates."""

    #: One candidate a cell (around, along the log; m).
    cell: tuple = (7e-3, 0.1)
    #: Half-length range, m.
    length: tuple = (0.015, 0.05)
    #: Share of cells with a check: share (1 - exp(-t / onset)), t in years.
    share: float = 0.7
    onset: float = 2.0
    #: Width at the middle: growing by width_per_year up to width_max, m.
    width_per_year: float = 0.12e-3
    width_max: float = 1.0e-3
    #: Depth of the groove in the relief, m.
    depth: float = 0.6e-3
    #: Darkening of lightness and added roughness where a check covers a texel.
    darkening: float = 0.55
    roughness: float = 0.1
    #: Offset of the checks' seed from the bake's.
    seed: int = 17


class Edges(NamedTuple):
    """Edges of checks and the arrises of the end faces: darkened (dirt) in a band
    and rounded as fibres loosen and wash out (weathered edges lose millimetres
    in a decade, weathering from two sides). Estimates."""

    #: Width of the darkened band: fresh, and its growth a year, m.
    band: float = 0.8e-3
    band_per_year: float = 0.5e-3
    #: Darkest factor at the edge: lightness times 1 - darkening.
    darkening: float = 0.35
    #: Rounding radius: sharp when sawn or split, growing a year up to a most, m.
    radius: float = 0.3e-3
    radius_per_year: float = 0.35e-3
    radius_max: float = 4.0e-3


class Cavity(NamedTuple):
    """Crack walls darken with depth into the check (cavity occlusion)."""

    #: Depth over which walls darken, m.
    depth: float = 0.008
    #: Darkest factor on lightness (deep inside a check).
    darkest: float = 0.25


class Model(NamedTuple):
    """Every parameter of the appearance model, by block."""

    colour_space: ColourSpace = ColourSpace()
    rings: Rings = Rings()
    weathering: Weathering = Weathering()
    roughness: Roughness = Roughness()
    relief: Relief = Relief()
    fibres: Fibres = Fibres()
    blotches: Mottle = BLOTCHES
    stains: Mottle = STAINS
    checks: Checks = Checks()
    edges: Edges = Edges()
    cavity: Cavity = Cavity()


#: The model.
MODEL = Model()


class SpeciesFigures(NamedTuple):
    """A species' figures the kernels read (:func:`woodgen.appearance.colour.species_figures`)."""

    #: Fresh CIELAB of sapwood, heartwood, earlywood and latewood.
    sapwood: tuple
    heartwood: tuple
    earlywood: tuple
    latewood: tuple
    #: Latewood share of a ring.
    latewood_fraction: float
    #: Greying and darkening times, years.
    greying_time: float
    darkening_time: float
    #: Ring width, m; erosion rate of the surface, m a year.
    ring_width: float
    erosion_rate: float


#: Channels of the texture baker's raster of mesh attributes: surface label, the
#: normal's vertical component, continuous ring position, radius (0 pith .. 1
#: surface), heartwood, depth into a crack (m), time its crack opened (years),
#: arc fraction (side) or m from the mouth (crack), position along the log (m).
A_LABEL, A_UP, A_RING, A_RN, A_HW, A_DEPTH, A_OPEN, A_S, A_X = range(9)
#: Channels of the baker's noise fields: fibre streaks, end-grain speckle, side
#: blotches, end-grain stains.
N_STREAK, N_FINE, N_BLOTCH, N_STAIN = range(4)
