"""The spec: every parameter of one woodgen asset, validated once.

A :class:`Spec` holds a species key, the log's size and age, simulation settings,
climate, and mesh/export settings. It is built from keyword arguments, a mapping
(``Spec.from_mapping``) or a TOML preset (``load_preset``); all three pass through
the same validation, which raises :class:`~woodgen.errors.SpecError` with one
readable line. Everything downstream of the spec trusts it.

Units: metres, years, fractions (moisture content 0.15 = 15 %).
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from collections.abc import Mapping
from typing import Any

from .errors import SpecError, SpecTypeError, WoodgenError
from .species import PROPERTIES, Species, check_override, load_species, species_keys

#: Named outdoor climates: mean equilibrium moisture content (EMC) of the air and
#: the seasonal half-amplitude (winter wetter). Figures from the Wood Handbook
#: FPL-GTR-190 ch. 13 (outdoor EMC ranges 12-20 % over the year in most of
#: Europe, Japan and the USA; 8-12 % in arid regions).
CLIMATES: dict[str, tuple[float, float]] = {
    "temperate": (0.15, 0.04),
    "humid": (0.18, 0.03),
    "dry": (0.10, 0.03),
    "constant": (0.15, 0.0),
}
SCHEDULES = ("moisture", "thesis")
TOPOLOGIES = ("varying", "stable")
UP_AXES = ("Y", "Z")
LAYOUTS = ("single", "payload")
FRACTURES = ("cohesive", "brittle")
GLTF_MODES = ("nodes", "morph")
#: glTF geometry compression (woodgen.export.gltf, "Compression").
GLTF_COMPRESSIONS = ("draco", "meshopt", "none")
#: Most levels of detail (``lods``): full, 1/4, 1/16 and a few hundred triangles
#: (woodgen.mesh.lod.DEFAULT_RATIOS).
MAX_LODS = 4
#: Playback frames (and USD time codes) per second of the written assets.
FRAMES_PER_SECOND = 24
MAX_FRAMES_PER_SECTION = 1000
#: Allowed edges of baked textures, pixels.
TEXTURE_SIZES = tuple(2 ** k for k in range(6, 14))  # 64 .. 8192
MIN_NODES, MAX_NODES = 2_000, 1_000_000
#: Peak resident memory of a run, bytes per lattice node (measured on the
#: 1M-node benchmark, with margin).
BYTES_PER_NODE = 3_000
#: USD metersPerUnit accepted: 0.1 mm to 1 km units (mm 0.001, cm 0.01, inch
#: 0.0254, foot 0.3048, m 1); outside it positions over- or underflow float32.
METERS_PER_UNIT_RANGE = (1e-4, 1e3)
SPECIES_OVERRIDABLE = {attr for attr, _, _ in PROPERTIES.values()}
#: Diameters accepted, m. Below 2 cm a stem is a twig with a handful of growth
#: rings at most, which a ring-resolved lattice cannot represent (its smallest
#: node budget would space nodes far closer than the wood's cells, and the
#: rings themselves vanish); above 3 m, no log.
DIAMETER_RANGE = (0.02, 3.0)
#: Smallest ring-boundary strength factor. Below 1 % of the clear wood's
#: strength a ring boundary carries nothing: it breaks under the first drying
#: stresses, so every boundary opens at once and the section falls apart into
#: loose rings (and the breaking cascade never settles), which is no log.
MIN_RING_BOUNDARY_STRENGTH = 0.01


def diameter_problem(d: float) -> str | None:
    """What is wrong with the diameter ``d`` (m), in one line, or None."""
    lo, hi = DIAMETER_RANGE
    if not math.isfinite(d) or d > hi or d <= 0:
        return f"diameter must be in [{lo:g}, {hi:g}] m, got {d:g}"
    if d < lo:
        return (f"diameter must be in [{lo:g}, {hi:g}] m, got {d:g}: below {lo * 100:g} cm a stem has too "
                f"few growth rings for a ring-resolved lattice")
    return None


def ring_boundary_problem(v: float) -> str | None:
    """What is wrong with the ring-boundary strength factor ``v``, in one line, or
    None."""
    lo = MIN_RING_BOUNDARY_STRENGTH
    if not math.isfinite(v) or v > 1.0 or v <= 0:
        return f"ring_boundary_strength must be in [{lo:g}, 1], got {v:g}"
    if v < lo:
        return (f"ring_boundary_strength must be in [{lo:g}, 1], got {v:g}: below {lo:g} the ring "
                f"boundaries carry nothing and the section falls apart into loose rings")
    return None


@dataclass(frozen=True)
class Spec:
    """All parameters of one asset. See the module docstring for units.

    Simulation: ``species`` (key of a bundled preset), ``diameter`` (m),
    ``length`` (m), ``years`` since felling, ``sections`` (time steps),
    ``nodes`` (lattice node budget), ``seed``, ``schedule`` ('moisture' or
    'thesis'), ``climate`` (a name in :data:`CLIMATES`), ``emc`` and
    ``emc_amplitude`` (override the climate's mean EMC and seasonal half-amplitude),
    ``ring_boundary_strength`` (1.0: sound wood; < 1 weakens springs across ring
    boundaries so ring shakes form), ``fracture`` ('cohesive': springs soften
    with the species' fracture energy, :mod:`woodgen.simulation.softening`; 'brittle': they
    snap, as in the thesis, docs/method.md step 7; default cohesive for the
    moisture schedule, brittle for the thesis one), ``species_overrides`` (Species attribute ->
    SI value).

    Mesh and export: ``topology`` ('stable', the default: one point count and face
    list for every Section, cracks opening by moving points; or 'varying'), ``segments`` (outline
    segments of the extruded section), ``crack_detail`` (max points per crack
    polyline), ``up_axis``, ``meters_per_unit``, ``age_variants`` (years),
    ``frames_per_section`` (playback frames per Section at 24 frames a
    second, in USD and glTF: Section k plays at ``k * frames_per_section / 24``
    s; the default 12 plays 24 Sections in 12 s), ``layout`` ('single' or
    'payload'), ``gltf_mode`` ('nodes': one node per Section switched by a STEP
    scale animation; 'morph': morph targets on the stable topology),
    ``gltf_compression`` ('draco', 'meshopt' or 'none': the GLB's geometry),
    ``texture_size`` (edge of baked textures, pixels: a power of two from
    :data:`TEXTURE_SIZES`), ``lods`` (levels of detail, 1 to :data:`MAX_LODS`:
    1 writes the full mesh only; n > 1 adds levels of 1/4, 1/16 and a few
    hundred triangles, in that order, :mod:`woodgen.mesh.lod`: a ``lod``
    variant set in USD, ``<stem>_lod<k>.glb`` files beside a ``.glb``).

    Growth rings (:mod:`woodgen.simulation.growth`; None takes the species'
    figure): ``ring_width_cv`` (CV of the year-to-year ring-width factor),
    ``ring_autocorrelation`` (its lag-1 autocorrelation), ``ring_age_trend``
    (width of the first rings over the last), ``pith_offset`` (pith off the
    centre, fraction of the radius), ``pith_angle`` (its direction, degrees;
    None: seeded), ``ring_lobes`` (lobes of the rings at the bark, fraction of the
    radius), ``reaction_wood`` (0..1, reaction wood on the wide side). The mean
    ring width is ``species_overrides.ring_width`` (m).
    Stem form and ends (:mod:`woodgen.mesh.form`; None: the species' figure,
    ``[form]`` in its file, for the stem position): ``stem_position`` ('butt',
    'middle' or 'top': which log of the stem; only butt logs flare), ``taper``
    (diameter loss, m per m of length; the butt end, at -X, thicker),
    ``ovality`` (largest / smallest diameter, >= 1), ``ovality_angle``
    (degrees of the major axis from up; None: seeded), ``sweep`` (bow: largest
    offset of the axis from the chord, m per m of length; seeded direction),
    ``flare`` (butt logs: extra radius at the butt end, fraction of the
    radius), ``end_angle`` (degrees off square of each end cut, seeded
    directions; 0 square), ``end_marks`` ('circular' saw arcs, 'chainsaw'
    grooves or 'none', in the end faces' normal map).
    Bark (:mod:`woodgen.simulation.bark`; None: the species' figure, ``[bark]``
    in its file): ``bark`` ('auto', the default: the species' choice, the
    ``default`` of its ``[bark]`` table, on for every bundled species; 'on';
    'off': the debarked log, wood only; or 'peeled', the same as 'off'), ``bark_thickness`` (m, single
    thickness at the log's diameter), ``bark_pattern`` ('strips', 'plates',
    'ridges'), ``bark_loosening_time`` (years, e-folding time of the attached
    bark area outdoors after the loosening onset).
    Arris (:mod:`woodgen.mesh.arris`): ``arris_rate`` (growth of the rounding
    radius of the end faces' edges in the mesh, mm per year outdoors; 0, the
    default for now: a square arris, the normal map rounds it; None: the
    species' erosion rate, ``erosion_mm_per_century`` in its file, times the edge
    factor 5).
    """

    species: str = "hinoki"
    diameter: float = 0.3
    length: float = 1.0
    years: float = 5.0
    sections: int = 24
    nodes: int = 10_000
    seed: int = 1
    schedule: str = "moisture"
    climate: str = "temperate"
    emc: float | None = None
    emc_amplitude: float | None = None
    ring_boundary_strength: float = 1.0
    fracture: str | None = None
    species_overrides: dict = field(default_factory=dict, compare=False, hash=False)
    topology: str = "stable"
    segments: int = 256
    crack_detail: int = 64
    up_axis: str = "Y"
    meters_per_unit: float = 1.0
    age_variants: tuple = ()
    frames_per_section: int = 12
    layout: str = "single"
    gltf_mode: str = "nodes"
    gltf_compression: str = "draco"
    texture_size: int = 2048
    lods: int = 1
    # growth rings (woodgen.simulation.growth); None: the species' figure ----
    ring_width_cv: float | None = None
    ring_autocorrelation: float | None = None
    ring_age_trend: float | None = None
    pith_offset: float | None = None
    pith_angle: float | None = None
    ring_lobes: float | None = None
    reaction_wood: float | None = None
    # stem form and ends (woodgen.mesh.form; checked in _validate_form) -----
    stem_position: str = "middle"
    taper: float | None = None
    ovality: float | None = None
    ovality_angle: float | None = None
    sweep: float | None = None
    flare: float | None = None
    end_angle: float = 0.0
    end_marks: str = "circular"
    # knots (woodgen.simulation.knots); None: the species' figures
    knots: str = "on"
    knot_density: float | None = None
    knot_size: float | None = None
    # branch stubs where knots reach the side (woodgen.simulation.knots.branch_stubs,
    # woodgen.mesh.stubs): 'species' or 'off'; a length (m) gives every knot on the side one
    branch_stubs: str = "species"
    branch_stub_length: float | None = None
    # bark (woodgen.simulation.bark, woodgen.mesh.bark; checked in _validate_bark) --
    bark: str = "auto"
    bark_thickness: float | None = None
    bark_pattern: str | None = None
    bark_loosening_time: float | None = None
    # arris rounded in the mesh as the log weathers (woodgen.mesh.arris)
    arris_rate: float | None = 0.0

    def __post_init__(self):
        _validate(self)

    # construction -------------------------------------------------------
    @classmethod
    def from_mapping(cls, data: dict[str, Any], origin: str = "spec") -> "Spec":
        """Build a spec from a plain mapping (a preset's contents, JSON).

        Unknown keys and wrong types raise :class:`SpecError`.
        """
        if not isinstance(data, Mapping):
            raise SpecTypeError(f"{origin}: a spec must be a mapping of parameters, got "
                                f"{type(data).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = sorted(str(k) for k in set(data) - names)
        if unknown:
            raise SpecError(f"{origin}: unknown parameter(s): {', '.join(unknown)}")
        kwargs = {}
        for f in fields(cls):
            if f.name in data:
                kwargs[f.name] = _coerce(f.name, data[f.name], origin)
        return cls(**kwargs)

    def replace(self, **changes) -> "Spec":
        """A validated copy with some parameters changed (``None`` values ignored)."""
        changes = {k: v for k, v in changes.items() if v is not None}
        merged = self.to_dict()
        merged.update(changes)
        return Spec.from_mapping(merged)

    # derived -------------------------------------------------------------
    def resolved_species(self) -> Species:
        """The species preset with ``species_overrides`` applied (SI units)."""
        sp = load_species(self.species)
        return sp.replace(**self.species_overrides) if self.species_overrides else sp

    def resolved_bark(self) -> dict | None:
        """The bark figures of this log (the species' ``[bark]`` table,
        :func:`woodgen.species.load_bark`, with this spec's ``bark_*`` fields;
        ``thickness`` scaled in proportion to the diameter from the species'
        reference diameter unless ``bark_thickness`` is given), or None for a
        debarked log (``bark`` 'off' or 'peeled', or 'auto' where the species'
        default is off)."""
        from .species import load_bark

        b = dict(load_bark(self.species))
        b["species_thickness"] = b["thickness"]  # at the reference diameter: the resistance's thickness
        if self.bark in ("off", "peeled") or (self.bark == "auto" and b["default"] != "on"):
            return None
        b["thickness"] = (self.bark_thickness if self.bark_thickness is not None
                          else b["thickness"] * self.diameter / b["reference_diameter"])
        if self.bark_pattern is not None:
            b["pattern"] = self.bark_pattern
        if self.bark_loosening_time is not None:
            b["loosening_time"] = self.bark_loosening_time
        return b

    def resolved_fracture(self) -> str:
        """'cohesive' or 'brittle': ``fracture``, or the schedule's default."""
        if self.fracture is not None:
            return self.fracture
        return "brittle" if self.schedule == "thesis" else "cohesive"

    @property
    def climate_emc(self) -> tuple[float, float]:
        """(mean EMC, seasonal half-amplitude), fractions."""
        mean, amp = CLIMATES[self.climate]
        return (mean if self.emc is None else self.emc,
                amp if self.emc_amplitude is None else self.emc_amplitude)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form; ``Spec.from_mapping(s.to_dict()) == s``."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                v = list(v)
            elif isinstance(v, dict):
                v = dict(sorted(v.items()))
            out[f.name] = v
        return out

    def to_json(self) -> str:
        """Canonical JSON (sorted keys, no whitespace) of :meth:`to_dict`."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    def input_hash(self) -> str:
        """sha256 of the canonical JSON plus the generator version."""
        from ._version import __version__

        return hashlib.sha256(f"{__version__}\n{self.to_json()}".encode()).hexdigest()

    def simulation_key(self) -> tuple:
        """The parameters the simulation depends on (mesh/export ones excluded)."""
        keys = ("species", "diameter", "years", "sections", "nodes", "seed", "schedule",
                "climate", "emc", "emc_amplitude", "ring_boundary_strength", "fracture") + GROWTH_FIELDS \
            + BARK_KEYS
        return tuple(getattr(self, k) for k in keys) + (json.dumps(self.species_overrides, sort_keys=True),)


#: ``woodgen generate --fast``, for look development: at most this many lattice
#: nodes, Sections and texels a texture edge, every other parameter as given.
#: Fewer nodes make a coarser crack pattern (the checks are fewer and wider
#: apart) and most of the time saved (the simulation); fewer Sections mean fewer
#: meshes and texture sets (the monthly mechanical steps stay, so the last
#: Section's cracks are those of the same lattice with more Sections); smaller
#: textures bake and encode faster and show the rings less finely.
FAST = {"nodes": 3_000, "sections": 6, "texture_size": 512}


def fast(spec: Spec) -> Spec:
    """``spec`` with :data:`FAST`'s limits: each of its parameters lowered to
    the limit when above it (a smaller value is kept)."""
    return spec.replace(**{k: min(getattr(spec, k), v) for k, v in FAST.items()})


def load_preset(path: str | os.PathLike, **overrides) -> Spec:
    """Read a TOML preset (flat ``key = value`` pairs, see ``samples/``).

    Overrides (``None`` ignored) replace preset values. Raises :class:`SpecError`
    for an unreadable or malformed file (with line number) or a bad value.
    """
    p = Path(path)
    data = read_toml(p, "preset")
    data.update({k: v for k, v in overrides.items() if v is not None})
    return Spec.from_mapping(data, origin=str(p))


def read_toml(path: Path, what: str) -> dict:
    """Read a TOML file (a preset, a farm spec); every failure is one SpecError line."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(f"{what} not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read {what} {path}: {exc}") from None
    return parse_toml(text, path)


def parse_toml(text: str, origin) -> dict:
    """``tomllib.loads`` with errors as one :class:`SpecError` line that always
    names the line (tomllib says "at end of document" for an unclosed value)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        if "end of document" in msg:
            msg = msg.replace("end of document", f"line {text.count(chr(10)) + 1}, end of file")
        raise SpecError(f"{origin}: malformed TOML: {msg}") from None


# validation ---------------------------------------------------------------

_TYPES = {f.name: f.type for f in fields(Spec)}


def _coerce(name: str, value: Any, origin: str) -> Any:
    """``value`` of parameter ``name`` as its declared type. Numbers stay numbers:
    a string (``"0.3"``) or a bool where a number goes raises
    :class:`SpecTypeError` naming the parameter, as the Python API does; the one
    string a number field takes is ``age_variants``' comma-separated list (the
    CLI's form)."""
    kind = _TYPES[name]
    try:
        if kind == "float":
            return float(_number(value))
        if kind == "float | None":
            return None if value is None else float(_number(value))
        if kind == "int":
            if isinstance(_number(value), float) and not value.is_integer():
                raise TypeError
            return int(value)
        if kind == "str | None":
            if value is not None and not isinstance(value, str):
                raise TypeError
            return value
        if kind == "str":
            if not isinstance(value, str):
                raise TypeError
            return value
        if kind == "tuple":
            if isinstance(value, str):
                return tuple(float(v) for v in value.split(",") if v.strip())
            return tuple(float(_number(v)) for v in value)
        if kind == "dict":
            if not isinstance(value, dict):
                raise TypeError
            out = {}
            for k, v in value.items():
                if isinstance(v, bool) or not isinstance(v, numbers.Real):
                    raise SpecTypeError(f"{origin}: '{name}.{k}' must be a number, got {_short(v)} "
                                        f"({type(v).__name__})")
                out[str(k)] = float(v)
            return out
    except SpecError:
        raise
    except (TypeError, ValueError, OverflowError):
        raise SpecTypeError(f"{origin}: '{name}' has a bad value {_short(value)} "
                            f"(expected {kind})") from None
    return value


def _number(value):
    """``value`` if it is a number (not a bool, not a string), else TypeError."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError
    return value


def _key(k: str) -> str:
    """A mapping key as an error line shows it: as written when it is a plain name,
    else as ``repr`` (a key holding a newline or a quote stays on one line)."""
    return k if k.isidentifier() else _short(k)


def _short(v, limit: int = 40) -> str:
    """``repr(v)``, cut to ``limit`` characters (an error line stays one short line)."""
    r = repr(v)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise SpecError(msg)


def _finite(name: str, v: float) -> None:
    try:
        ok = _is_real(v) and math.isfinite(v)
    except OverflowError:  # an int too large for a float
        ok = False
    _check(ok, f"{name} must be a finite number, got {_short(v)}")


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _is_integral(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _check_types(s: Spec) -> None:
    """Every field has its declared type (a Python API caller can pass anything):
    :class:`SpecTypeError` naming the parameter. NumPy scalars become Python ones."""
    for f in fields(s):
        name, kind, v = f.name, _TYPES[f.name], getattr(s, f.name)
        if kind in ("float", "float | None"):
            if v is None and kind == "float | None":
                continue
            if not _is_real(v):
                raise SpecTypeError(f"{name} must be a number, got {_short(v)} ({type(v).__name__})")
            if type(v) not in (int, float):
                object.__setattr__(s, name, float(v))
        elif kind == "int":
            if not _is_integral(v):
                raise SpecTypeError(f"{name} must be a whole number, got {_short(v)} ({type(v).__name__})")
            if type(v) is not int:
                object.__setattr__(s, name, int(v))
        elif kind in ("str", "str | None"):
            if not (isinstance(v, str) or (v is None and kind == "str | None")):
                raise SpecTypeError(f"{name} must be a string, got {_short(v)} ({type(v).__name__})")
        elif kind == "tuple":
            if isinstance(v, (str, bytes)) or not isinstance(v, (tuple, list)) \
                    or not all(_is_real(a) for a in v):
                raise SpecTypeError(f"{name} must be a sequence of numbers, got {_short(v)}")
            if type(v) is not tuple or not all(type(a) in (int, float) for a in v):
                object.__setattr__(s, name, tuple(a if type(a) in (int, float) else float(a)
                                                  for a in v))
        elif kind == "dict":
            if not isinstance(v, dict):
                raise SpecTypeError(f"{name} must be a mapping, got {_short(v)} ({type(v).__name__})")
            for k, x in v.items():
                if not isinstance(k, str):
                    raise SpecTypeError(f"{name} keys must be strings, got {_short(k)}")
                if not _is_real(x):
                    raise SpecTypeError(f"{name}.{_key(k)} must be a number, got {_short(x)}")


#: The spec's growth-ring fields, each (lowest, highest) accepted.
GROWTH_RANGES = {
    "ring_width_cv": (0.0, 0.8),
    "ring_autocorrelation": (-0.5, 0.95),
    "ring_age_trend": (1.0, 5.0),
    "pith_offset": (0.0, 0.3),
    "pith_angle": (-360.0, 360.0),
    "ring_lobes": (0.0, 0.08),
    "reaction_wood": (0.0, 1.0),
}
GROWTH_FIELDS = tuple(GROWTH_RANGES)
_GROWTH_WHY = {
    "ring_width_cv": "above 0.8 one year's ring is often several times the next's",
    "ring_autocorrelation": "the climate series' lag-1 autocorrelation",
    "ring_age_trend": "width of the first rings over the last; below 1 rings widen towards the bark",
    "pith_offset": "fraction of the radius; beyond 0.3 the narrow side's rings crowd below a lattice cell",
    "pith_angle": "degrees",
    "ring_lobes": "fraction of the radius; beyond 0.08 the outline stops being convex",
    "reaction_wood": "0 none, 1 every leaning year",
}


def _validate_growth(s: Spec) -> None:
    """The growth-ring fields: each None (the species' figure) or a finite number
    in :data:`GROWTH_RANGES`; one :class:`SpecError` line naming the field."""
    _check_ranges(s, GROWTH_RANGES, _GROWTH_WHY)


def _check_ranges(s: Spec, ranges: dict, why: dict | None = None) -> None:
    """Each field of ``ranges`` ({name: (lowest, highest)}) None or a finite number
    within its range; the error line says why the range is what it is (``why``)."""
    for name, (lo, hi) in ranges.items():
        v = getattr(s, name)
        if v is None:
            continue
        _finite(name, v)
        reason = f" ({why[name]})" if why and name in why else ""
        _check(lo <= v <= hi, f"{name} must be in [{lo:g}, {hi:g}]{reason}, got {v:g}")


def _validate(s: Spec) -> None:
    _check_types(s)
    _validate_growth(s)
    for name in ("diameter", "length", "years", "ring_boundary_strength", "meters_per_unit"):
        _finite(name, getattr(s, name))
    if s.species not in species_keys():
        raise WoodgenError(f"unknown species '{s.species}' (known: {', '.join(species_keys())})")
    problem = diameter_problem(s.diameter)
    _check(problem is None, problem)
    _check(0 < s.length <= 20.0, f"length must be in (0, 20] m, got {s.length:g}")
    _check(0 <= s.years <= 500, f"years must be in [0, 500], got {s.years:g}")
    _check(1 <= s.sections <= 5000, f"sections must be in [1, 5000], got {s.sections}")
    _check(MIN_NODES <= s.nodes <= MAX_NODES,
           f"nodes must be in [{MIN_NODES}, {MAX_NODES}], got {s.nodes}")
    avail = _available_memory()
    if avail is not None:
        _check(s.nodes * BYTES_PER_NODE <= avail,
               f"nodes = {s.nodes} needs about {s.nodes * BYTES_PER_NODE / 1e9:.1f} GB, "
               f"more than the {avail / 1e9:.1f} GB available")
    _check(0 <= s.seed < 2**63, f"seed must be in [0, 2^63), got {s.seed}")
    _check(s.schedule in SCHEDULES, f"schedule must be one of {', '.join(SCHEDULES)}, got '{s.schedule}'")
    _check(s.climate in CLIMATES, f"climate must be one of {', '.join(CLIMATES)}, got '{s.climate}'")
    if s.emc is not None:
        _finite("emc", s.emc)
        _check(0.02 <= s.emc <= 0.28, f"emc must be in [0.02, 0.28] (fraction), got {s.emc:g}")
    if s.emc_amplitude is not None:
        _finite("emc_amplitude", s.emc_amplitude)
        _check(0 <= s.emc_amplitude <= 0.1, f"emc_amplitude must be in [0, 0.1], got {s.emc_amplitude:g}")
    mean, amp = s.climate_emc
    _check(mean - amp >= 0.01 and mean + amp <= 0.3,
           f"climate EMC {mean:g} +- {amp:g} leaves the range 0.01 to 0.30")
    problem = ring_boundary_problem(s.ring_boundary_strength)
    _check(problem is None, problem)
    _check(s.fracture is None or s.fracture in FRACTURES,
           f"fracture must be one of {', '.join(FRACTURES)}, got '{s.fracture}'")
    bad = sorted(set(s.species_overrides) - SPECIES_OVERRIDABLE)
    _check(not bad, f"unknown species override(s): {', '.join(map(_key, bad))}")
    for k, v in s.species_overrides.items():
        _finite(f"species_overrides.{k}", v)
        check_override(k, float(v))
    _check(s.topology in TOPOLOGIES, f"topology must be one of {', '.join(TOPOLOGIES)}, got '{s.topology}'")
    _check(16 <= s.segments <= 8192, f"segments must be in [16, 8192], got {s.segments}")
    _check(4 <= s.crack_detail <= 4096, f"crack_detail must be in [4, 4096], got {s.crack_detail}")
    _check(s.up_axis in UP_AXES, f"up_axis must be Y or Z, got '{s.up_axis}'")
    lo, hi = METERS_PER_UNIT_RANGE
    _check(lo <= s.meters_per_unit <= hi,
           f"meters_per_unit must be in [{lo:g}, {hi:g}], got {s.meters_per_unit:g}")
    for a in s.age_variants:
        _finite("age_variants", a)
        _check(0 <= a <= s.years, f"age variant {a:g} must be in [0, years={s.years:g}]")
    _check(_is_int(s.frames_per_section) and 1 <= s.frames_per_section <= MAX_FRAMES_PER_SECTION,
           f"frames_per_section must be a whole number in [1, {MAX_FRAMES_PER_SECTION}], "
           f"got {s.frames_per_section!r}")
    _check(_is_int(s.texture_size) and s.texture_size in TEXTURE_SIZES,
           f"texture_size must be a power of two from {TEXTURE_SIZES[0]} to {TEXTURE_SIZES[-1]}, "
           f"got {s.texture_size!r}")
    _check(_is_int(s.lods) and 1 <= s.lods <= MAX_LODS,
           f"lods must be a whole number in [1, {MAX_LODS}] (1: the full mesh only), got {s.lods!r}")
    _check(s.layout in LAYOUTS, f"layout must be one of {', '.join(LAYOUTS)}, got '{s.layout}'")
    _check(s.gltf_compression in GLTF_COMPRESSIONS,
           f"gltf_compression must be one of {', '.join(GLTF_COMPRESSIONS)}, got '{s.gltf_compression}'")
    _check(s.gltf_mode in GLTF_MODES,
           f"gltf_mode must be one of {', '.join(GLTF_MODES)}, got '{s.gltf_mode}'")
    _validate_form(s)
    _validate_knots(s)
    _validate_stubs(s)
    _validate_bark(s)
    _check_ranges(s, ARRIS_RANGES)


#: Knots on or off (woodgen.simulation.knots).
KNOT_MODES = ("on", "off")
#: Ranges of the knot fields: factors on the species' branch count and diameter.
KNOT_RANGES = {"knot_density": (0.0, 5.0), "knot_size": (0.2, 3.0)}
_KNOT_WHY = {"knot_density": "a factor on the species' branches per whorl / per m; 0: no knots",
             "knot_size": "a factor on the species' branch diameter"}


def _validate_knots(s: Spec) -> None:
    """The knot fields: one :class:`SpecError` line each."""
    _check(s.knots in KNOT_MODES, f"knots must be one of {', '.join(KNOT_MODES)}, got '{s.knots}'")
    _check_ranges(s, KNOT_RANGES, _KNOT_WHY)


#: Branch stub choices (woodgen.simulation.knots.branch_stubs): the species' or none.
STUB_MODES = ("species", "off")
#: Range of the branch stub length override, m (woodgen.simulation.knots.branch_stubs).
STUB_RANGES = {"branch_stub_length": (0.001, 0.3)}


def _validate_stubs(s: Spec) -> None:
    """The branch stub fields: one :class:`SpecError` line each."""
    _check(s.branch_stubs in STUB_MODES,
           f"branch_stubs must be one of {', '.join(STUB_MODES)}, got '{s.branch_stubs}'")
    _check_ranges(s, STUB_RANGES, {"branch_stub_length": "m above the wood; 1 mm to 30 cm"})


#: Bark choices: the species' default, on, off, peeled (debarked: the same as off).
BARK_CHOICES = ("auto", "on", "off", "peeled")
#: Spec fields of the bark, in the simulation key (the bark resists drying).
BARK_KEYS = ("bark", "bark_thickness", "bark_pattern", "bark_loosening_time")
#: Ranges of the bark fields: thickness (m), loosening time (years).
BARK_RANGES = {"bark_thickness": (0.0005, 0.1), "bark_loosening_time": (0.01, 500.0)}


def _validate_bark(s: Spec) -> None:
    """The bark fields: one :class:`SpecError` line each."""
    from .species import BARK_PATTERNS

    _check(s.bark in BARK_CHOICES, f"bark must be one of {', '.join(BARK_CHOICES)}, got '{s.bark}'")
    _check(s.bark_pattern is None or s.bark_pattern in BARK_PATTERNS,
           f"bark_pattern must be one of {', '.join(BARK_PATTERNS)}, got '{s.bark_pattern}'")
    _check_ranges(s, BARK_RANGES, {"bark_thickness": "m, single bark thickness; 0.5 mm to 10 cm",
                                   "bark_loosening_time": "years"})
    if s.bark_thickness is not None:
        _check(s.bark_thickness <= 0.2 * s.diameter,
               f"bark_thickness {s.bark_thickness:g} m is more than a fifth of the diameter {s.diameter:g} m")


#: Stem positions of a log (woodgen.mesh.form): butt (the lowest, with root
#: flare), middle, top.
STEM_POSITIONS = ("butt", "middle", "top")
#: Saw marks on the end faces (their normal map): circular saw arcs, chainsaw
#: grooves, or none (a smooth cut).
END_MARKS = ("circular", "chainsaw", "none")
#: Ranges of the stem form fields (woodgen.mesh.form): taper (m per m), ovality,
#: ovality_angle (degrees), sweep (m per m), flare (fraction), end_angle (degrees).
FORM_RANGES = {"taper": (0.0, 0.05), "ovality": (1.0, 1.3), "ovality_angle": (-360.0, 360.0),
               "sweep": (0.0, 0.03), "flare": (0.0, 0.6), "end_angle": (0.0, 15.0)}


#: Range of the arris field (woodgen.mesh.arris): radius growth, mm per year.
ARRIS_RANGES = {"arris_rate": (0.0, 5.0)}


def _validate_form(s: Spec) -> None:
    """The stem form and end fields: one :class:`SpecError` line each."""
    _check(s.stem_position in STEM_POSITIONS,
           f"stem_position must be one of {', '.join(STEM_POSITIONS)}, got '{s.stem_position}'")
    _check(s.end_marks in END_MARKS, f"end_marks must be one of {', '.join(END_MARKS)}, got '{s.end_marks}'")
    _check_ranges(s, FORM_RANGES)
    if s.taper is not None:
        # the top end must keep most of its diameter
        _check(s.taper * s.length <= 0.5 * s.diameter,
               f"taper {s.taper:g} m/m over length {s.length:g} m loses {s.taper * s.length:g} m, more than "
               f"half the diameter {s.diameter:g} m")
    if s.flare is not None and s.flare > 0:
        _check(s.stem_position == "butt", f"flare {s.flare:g} needs stem_position = 'butt' (only butt logs "
                                          f"flare), got '{s.stem_position}'")
    if s.end_angle:
        _check(math.tan(math.radians(s.end_angle)) * s.diameter < 0.25 * s.length,
               f"end_angle {s.end_angle:g} degrees on a {s.diameter:g} m log {s.length:g} m long: the two cuts "
               f"would come within half the length of each other")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _available_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def require_spec(spec, where: str) -> "Spec":
    """``spec`` itself if it is a :class:`Spec`, else :class:`SpecTypeError` naming
    ``where`` (a Python API caller passed a species key, None, a dict...)."""
    if not isinstance(spec, Spec):
        hint = f"; use Spec(species={spec!r})" if isinstance(spec, str) else ""
        raise SpecTypeError(f"{where}: spec must be a woodgen.Spec, got {_short(spec)} "
                            f"({type(spec).__name__}){hint}")
    return spec
