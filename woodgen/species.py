"""Species presets: real wood properties, each with its source.

The data live in ``woodgen/data/species/<key>.toml``, one file per species. Every
number is an inline table ``{ value = ..., source = "...", estimate = false }``;
``estimate = true`` marks a figure borrowed from the closest species.

:func:`load_species` returns a :class:`Species` in SI units (fractions, Pa, m,
kg/m^3, m^2/s, years); the TOML keeps the units the literature uses (%, GPa, MPa,
mm) so each figure can be checked against its source at a glance.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources

from .errors import SpecError, WoodgenError

#: property key in the TOML -> (Species attribute, factor to SI, plausible SI range)
PROPERTIES: dict[str, tuple[str, float, tuple[float, float]]] = {
    "shrinkage_radial_pct": ("shrinkage_radial", 0.01, (0.005, 0.15)),
    "shrinkage_tangential_pct": ("shrinkage_tangential", 0.01, (0.01, 0.15)),
    "fsp_pct": ("fsp", 0.01, (0.20, 0.35)),
    "basic_density_kg_m3": ("basic_density", 1.0, (250.0, 900.0)),
    "e_longitudinal_gpa": ("e_longitudinal", 1e9, (4e9, 20e9)),
    "er_over_el": ("er_over_el", 1.0, (0.02, 0.25)),
    "et_over_el": ("et_over_el", 1.0, (0.01, 0.15)),
    "tensile_perp_mpa": ("tensile_perp", 1e6, (0.5e6, 12e6)),
    "fracture_energy_j_m2": ("fracture_energy", 1.0, (20.0, 2000.0)),
    "ring_width_mm": ("ring_width", 1e-3, (0.5e-3, 10e-3)),
    "latewood_fraction": ("latewood_fraction", 1.0, (0.05, 0.6)),
    "heartwood_fraction": ("heartwood_fraction", 1.0, (0.0, 0.95)),
    "green_mc_heartwood_pct": ("green_mc_heartwood", 0.01, (0.25, 1.5)),
    "green_mc_sapwood_pct": ("green_mc_sapwood", 0.01, (0.3, 2.5)),
    "diffusivity_m2_s": ("diffusivity", 1.0, (1e-12, 1e-8)),
    "greying_time_years": ("greying_time", 1.0, (0.05, 10.0)),
    "erosion_mm_per_century": ("erosion_rate", 1e-5, (0.5e-5, 30e-5)),
    "darkening_time_years": ("darkening_time", 1.0, (0.5, 50.0)),
    # growth (woodgen.simulation.growth)
    "ring_width_cv": ("ring_width_cv", 1.0, (0.0, 0.8)),
    "ring_autocorrelation": ("ring_autocorrelation", 1.0, (-0.5, 0.95)),
    "ring_age_trend": ("ring_age_trend", 1.0, (1.0, 5.0)),
    "pith_offset_pct": ("pith_offset", 0.01, (0.0, 0.3)),
    "ring_lobes_pct": ("ring_lobes", 0.01, (0.0, 0.08)),
    "reaction_wood": ("reaction_wood", 1.0, (0.0, 1.0)),
    "reaction_shrinkage_longitudinal_pct": ("reaction_shrinkage_longitudinal", 0.01, (0.0005, 0.07)),
    "reaction_transverse_shrinkage_ratio": ("reaction_transverse_shrinkage", 1.0, (0.3, 2.0)),
    "reaction_density_ratio": ("reaction_density", 1.0, (0.8, 1.8)),
}
#: Where each plausible range comes from. The ranges bound every bundled species
#: file and every ``species_overrides`` value of a spec; each spans the literature's
#: figures for temperate softwoods and hardwoods with a margin, and excludes values
#: the model cannot run with (zero widths, zero diffusivity, FSP far from 30 %).
RANGE_SOURCES: dict[str, str] = {
    "shrinkage_radial_pct": "Wood Handbook FPL-GTR-190 Table 4-3: radial shrinkage green to "
                            "oven-dry of US species about 2-8 %",
    "shrinkage_tangential_pct": "Wood Handbook FPL-GTR-190 Table 4-3: tangential shrinkage about "
                                "4-12 %",
    "fsp_pct": "Wood Handbook FPL-GTR-190 ch. 4 'Fiber Saturation and Maximum Moisture Content': "
               "FSP averages about 30 %; Siau 1984 (Transport Processes in Wood): 20-35 % by species",
    "basic_density_kg_m3": "Wood Handbook FPL-GTR-190 Table 5-3a: specific gravity (green volume) "
                           "of US species about 0.29-0.81",
    "e_longitudinal_gpa": "Wood Handbook FPL-GTR-190 Table 5-3a: MOE at 12 % MC of US species "
                          "about 5.5-17 GPa",
    "er_over_el": "Wood Handbook FPL-GTR-190 Table 5-1: E_R/E_L of softwoods and hardwoods "
                  "about 0.04-0.17 (white oak 0.163)",
    "et_over_el": "Wood Handbook FPL-GTR-190 Table 5-1: E_T/E_L about 0.015-0.10",
    "tensile_perp_mpa": "Wood Handbook FPL-GTR-190 Table 5-3a: tension perpendicular to grain "
                        "at 12 % MC about 1.5-8 MPa",
    "fracture_energy_j_m2": "Larsen & Gustafsson 1990 (CIB-W18 23-19-2), Stanzl-Tschegg et al. "
                            "1995: mode I fracture energy across the grain of order 100-1000 J/m^2",
    "ring_width_mm": "woodgen estimate: growth rings of logs of 1-6 mm (4-25 rings per inch, the "
                     "span Wood Handbook FPL-GTR-190 ch. 6 grading rules work with), margin for "
                     "suppressed and fast growth",
    "latewood_fraction": "woodgen estimate: latewood share of a ring roughly 10-50 % in softwoods "
                         "and ring-porous hardwoods (Wood Handbook FPL-GTR-190 ch. 2, qualitative)",
    "heartwood_fraction": "woodgen estimate from Wood Handbook FPL-GTR-190 ch. 2 (sapwood a few "
                          "to many cm wide): heartwood radius from 0 to most of the log radius",
    "green_mc_heartwood_pct": "Wood Handbook FPL-GTR-190 Table 4-1: average green MC of "
                              "heartwood about 30-120 %",
    "green_mc_sapwood_pct": "Wood Handbook FPL-GTR-190 Table 4-1: average green MC of sapwood "
                            "about 40-250 %",
    "diffusivity_m2_s": "Siau 1984 (Transport Processes in Wood); Wood Handbook FPL-GTR-190 ch. 4: "
                        "transverse bound-water diffusivity about 1e-11 to 1e-9 m^2/s",
    "greying_time_years": "Wood Handbook FPL-GTR-190 ch. 16 (weathering: colour change within "
                          "weeks to months of exposure); Williams 2005",
    "erosion_mm_per_century": "Wood Handbook FPL-GTR-190 ch. 16 and Williams 2005: weathered "
                              "surfaces erode about 3-13 mm a century",
    "darkening_time_years": "Feist & Hon 1984 (Adv. Chem. Ser. 207): surface moulds and dirt "
                            "darken weathered wood over years to decades",
    "ring_width_cv": "woodgen estimate: year-to-year ring-width variation of temperate trees, "
                     "from complacent (CV near 0) to sensitive series (Fritts 1976, Tree Rings "
                     "and Climate, ch. 6: mean sensitivity up to about 0.6)",
    "ring_autocorrelation": "woodgen estimate: first-order autocorrelation of raw ring-width "
                            "series, about 0 to 0.9 (Fritts 1976 ch. 6; Cook & Kairiukstis 1990, "
                            "Methods of Dendrochronology)",
    "ring_age_trend": "woodgen estimate: juvenile rings up to a few times wider than mature ones "
                      "(negative exponential growth curve, Fritts 1976 ch. 6)",
    "pith_offset_pct": "woodgen estimate: the pith of sawlogs up to about a third of the radius "
                       "off centre in leaning stems (Panshin & de Zeeuw, Textbook of Wood "
                       "Technology, eccentric growth)",
    "ring_lobes_pct": "woodgen estimate: rings out of round by a few percent of the radius; "
                      "bounded so the outline stays convex",
    "reaction_wood": "woodgen intensity 0 (none) to 1 (every leaning year's rings on the wide "
                     "side are reaction wood)",
    "reaction_shrinkage_longitudinal_pct": "Wood Handbook FPL-GTR-190 ch. 4 (longitudinal "
                                           "shrinkage 0.1-0.2 % in normal wood, reaction wood "
                                           "up to several percent)",
    "reaction_transverse_shrinkage_ratio": "woodgen estimate: transverse shrinkage of reaction "
                                           "wood from well below to above normal wood's "
                                           "(Timell 1986; Panshin & de Zeeuw)",
    "reaction_density_ratio": "woodgen estimate: reaction wood up to about 1.5x the density of "
                              "normal wood (Timell 1986, Compression Wood in Gymnosperms)",
}
#: Species attribute (SI) -> its TOML key.
ATTRIBUTE_KEYS = {attr: key for key, (attr, _, _) in PROPERTIES.items()}
COLOURS = ("sapwood", "heartwood", "earlywood", "latewood")


def check_override(attr: str, value: float) -> None:
    """Raise :class:`WoodgenError` unless ``value`` (SI units) of Species attribute
    ``attr`` lies in its plausible range (:data:`PROPERTIES`, sources in
    :data:`RANGE_SOURCES`)."""
    key = ATTRIBUTE_KEYS[attr]
    _, factor, (lo, hi) = PROPERTIES[key]
    if not lo <= value <= hi:
        raise SpecError(
            f"species_overrides.{attr} = {value:g} is outside the plausible range {lo:g} to "
            f"{hi:g} (SI units; source: {RANGE_SOURCES[key].split(':')[0]})")


@dataclass(frozen=True)
class Species:
    """Wood properties of one species, SI units.

    Attributes
    ----------
    shrinkage_radial, shrinkage_tangential : float
        Free shrinkage green to oven-dry, fraction (0.036 = 3.6 %).
    fsp : float
        Fibre saturation point, moisture content fraction (kg water / kg dry wood).
    basic_density : float
        Oven-dry mass over green volume, kg/m^3.
    e_longitudinal : float
        Young's modulus along the grain E_L, Pa.
    er_over_el, et_over_el : float
        Ratios E_R/E_L and E_T/E_L.
    tensile_perp : float
        Tensile strength perpendicular to the grain, Pa.
    fracture_energy : float
        Mode I fracture energy perpendicular to the grain (a crack along the
        grain), J/m^2: the work to open a unit area of crack
        (:mod:`woodgen.simulation.softening`).
    ring_width : float
        Typical growth-ring width, m.
    latewood_fraction : float
        Fraction of each ring that is latewood.
    heartwood_fraction : float
        Heartwood radius over log radius.
    green_mc_heartwood, green_mc_sapwood : float
        Moisture content of green (freshly felled) wood, fraction.
    diffusivity : float
        Transverse moisture diffusivity below FSP, m^2/s.
    greying_time : float
        Time outdoors for the side grain to go most of the way (1 - 1/e) to
        weathered grey, years.
    erosion_rate : float
        Loss of the weathered surface to light and rain, m per year (earlywood
        faster than latewood, which is left standing as raised grain).
    darkening_time : float
        Time outdoors over which weathered grey darkens most of the way (1 - 1/e)
        with dirt and surface moulds, years (after the greying).
    colours : dict[str, str]
        sRGB hex colour of fresh wood for 'sapwood', 'heartwood', 'earlywood',
        'latewood'.
    sources : dict[str, str]
        Source of each figure, keyed like the TOML.
    estimates : tuple[str, ...]
        TOML keys whose figure is an estimate from a related species.
    """

    key: str
    name: str
    latin: str
    group: str
    shrinkage_radial: float
    shrinkage_tangential: float
    fsp: float
    basic_density: float
    e_longitudinal: float
    er_over_el: float
    et_over_el: float
    tensile_perp: float
    fracture_energy: float
    ring_width: float
    latewood_fraction: float
    heartwood_fraction: float
    green_mc_heartwood: float
    green_mc_sapwood: float
    diffusivity: float
    greying_time: float
    erosion_rate: float
    darkening_time: float
    ring_width_cv: float
    ring_autocorrelation: float
    ring_age_trend: float
    pith_offset: float
    ring_lobes: float
    reaction_wood: float
    reaction_shrinkage_longitudinal: float
    reaction_transverse_shrinkage: float
    reaction_density: float
    colours: dict = field(default_factory=dict, compare=False, hash=False)
    sources: dict = field(default_factory=dict, compare=False, hash=False)
    estimates: tuple = ()

    @property
    def e_radial(self) -> float:
        """E_R in Pa."""
        return self.e_longitudinal * self.er_over_el

    @property
    def e_tangential(self) -> float:
        """E_T in Pa."""
        return self.e_longitudinal * self.et_over_el

    def replace(self, **changes) -> "Species":
        """A copy with some SI attributes changed (used for spec overrides)."""
        from dataclasses import replace

        return replace(self, **changes)

    def summary(self) -> dict:
        """Plain-JSON summary in the literature's units, for ``woodgen species``."""
        out = {"key": self.key, "name": self.name, "latin": self.latin, "group": self.group}
        for toml_key, (attr, factor, _) in PROPERTIES.items():
            out[toml_key] = round(getattr(self, attr) / factor, 12)
        out["colours"] = dict(self.colours)
        out["estimates"] = list(self.estimates)
        return out


def _species_dir():
    return resources.files("woodgen").joinpath("data", "species")


def species_keys() -> list[str]:
    """Keys of every bundled species preset, sorted."""
    return sorted(p.name[: -len(".toml")] for p in _species_dir().iterdir() if p.name.endswith(".toml"))


def parse_species(text: str, origin: str = "<string>") -> Species:
    """Parse one species TOML document into a :class:`Species` (SI units).

    Raises :class:`WoodgenError` naming the file and the problem when the TOML is
    malformed, a field is missing, has no source, or lies outside its plausible range.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise WoodgenError(f"{origin}: malformed TOML: {exc}") from None
    try:
        props = doc["properties"]
        cols = doc["colours"]
        values, sources, estimates = {}, {}, []
        for toml_key, (attr, factor, (lo, hi)) in PROPERTIES.items():
            entry = props[toml_key]
            if not isinstance(entry, dict) or "value" not in entry or not entry.get("source"):
                raise WoodgenError(f"{origin}: '{toml_key}' needs a value and a source")
            value = float(entry["value"]) * factor
            if not lo <= value <= hi:
                raise WoodgenError(
                    f"{origin}: '{toml_key}' = {entry['value']} is outside the plausible range "
                    f"{lo / factor:g} to {hi / factor:g}"
                )
            values[attr] = value
            sources[toml_key] = str(entry["source"])
            if entry.get("estimate", False):
                estimates.append(toml_key)
        colours = {}
        for name in COLOURS:
            entry = cols[name]
            hexval = str(entry["value"])
            if len(hexval) != 7 or hexval[0] != "#":
                raise WoodgenError(f"{origin}: colour '{name}' must be '#RRGGBB', got {hexval!r}")
            int(hexval[1:], 16)
            colours[name] = hexval.upper()
            sources[f"colour_{name}"] = str(entry.get("source", ""))
            if entry.get("estimate", False):
                estimates.append(f"colour_{name}")
        return Species(
            key=str(doc["key"]),
            name=str(doc["name"]),
            latin=str(doc["latin"]),
            group=str(doc.get("group", "softwood")),
            colours=colours,
            sources=sources,
            estimates=tuple(estimates),
            **values,
        )
    except KeyError as exc:
        raise WoodgenError(f"{origin}: missing field {exc}") from None
    except (TypeError, ValueError) as exc:
        if isinstance(exc, WoodgenError):
            raise
        raise WoodgenError(f"{origin}: bad value: {exc}") from None


@lru_cache(maxsize=None)
def load_species(key: str) -> Species:
    """Load a bundled species preset by key (e.g. ``"hinoki"``).

    Raises :class:`WoodgenError` for an unknown key, listing the known ones.
    """
    keys = species_keys()
    if key not in keys:
        raise WoodgenError(f"unknown species '{key}' (known: {', '.join(keys)})")
    path = _species_dir().joinpath(f"{key}.toml")
    return parse_species(path.read_text(encoding="utf-8"), origin=f"species/{key}.toml")


#: The ``[form]`` table of a species file (stem form, :mod:`woodgen.mesh.form`):
#: TOML key -> (name in :func:`load_form`, factor to SI, plausible SI range).
FORM_FIELDS = {
    "taper_butt_cm_per_m": ("taper_butt", 0.01, (0.0, 0.08)),
    "taper_middle_cm_per_m": ("taper_middle", 0.01, (0.0, 0.08)),
    "taper_top_cm_per_m": ("taper_top", 0.01, (0.0, 0.08)),
    "ovality": ("ovality", 1.0, (1.0, 1.5)),
    "sweep_cm_per_m": ("sweep", 0.01, (0.0, 0.05)),
    "butt_flare": ("flare", 1.0, (0.0, 1.0)),
    "flare_length_diameters": ("flare_length", 1.0, (0.1, 5.0)),
}


def _species_doc(key: str) -> tuple[str, dict]:
    """(origin, parsed TOML) of a bundled species' file; :class:`WoodgenError` for
    an unknown species or malformed TOML."""
    keys = species_keys()
    if key not in keys:
        raise WoodgenError(f"unknown species '{key}' (known: {', '.join(keys)})")
    origin = f"species/{key}.toml"
    try:
        return origin, tomllib.loads(_species_dir().joinpath(f"{key}.toml").read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise WoodgenError(f"{origin}: malformed TOML: {exc}") from None


def _species_table(key: str, name: str, what: str) -> tuple[str, dict]:
    """(origin, the ``[name]`` table) of a bundled species' file; one
    :class:`WoodgenError` line when the table is missing (``what``: what it holds)."""
    origin, doc = _species_doc(key)
    table = doc.get(name)
    if not isinstance(table, dict):
        raise WoodgenError(f"{origin}: missing the [{name}] table ({what})")
    return origin, table


def _table_figures(table: dict, fields: dict, what: str, origin: str) -> tuple[dict, dict]:
    """({name: SI value}, {TOML key: source}) of a species table's numeric
    ``fields`` (TOML key -> (name, factor to SI, plausible SI range)): each needs a
    value and a source and lies in its range, else one :class:`WoodgenError`
    line naming ``origin`` and ``what`` (the table)."""
    out, sources = {}, {}
    for toml_key, (name, factor, (lo, hi)) in fields.items():
        entry = table.get(toml_key)
        if not isinstance(entry, dict) or "value" not in entry or not entry.get("source"):
            raise WoodgenError(f"{origin}: {what} '{toml_key}' needs a value and a source")
        try:
            value = float(entry["value"]) * factor
        except (TypeError, ValueError):
            raise WoodgenError(f"{origin}: {what} '{toml_key}' must be a number, got {entry['value']!r}") from None
        if not (math.isfinite(value) and lo <= value <= hi):
            raise WoodgenError(f"{origin}: {what} '{toml_key}' = {entry['value']} is outside the plausible "
                               f"range {lo / factor:g} to {hi / factor:g}")
        out[name] = value
        sources[toml_key] = str(entry["source"])
    return out, sources


@lru_cache(maxsize=None)
def load_form(key: str) -> dict:
    """The stem form figures of a bundled species (its ``[form]`` table), SI:
    ``taper_butt``, ``taper_middle``, ``taper_top`` (diameter loss, m per m),
    ``ovality`` (largest / smallest diameter), ``sweep`` (largest axis offset per
    m of length), ``flare`` (extra radius at the butt end of a butt log,
    fraction), ``flare_length`` (its e-folding length, in diameters), and
    ``sources`` (TOML key -> source). Raises :class:`WoodgenError` naming the file
    for a missing or unsourced figure or one outside its plausible range."""
    origin, table = _species_table(key, "form", "stem form")
    out, sources = _table_figures(table, FORM_FIELDS, "form", origin)
    out["sources"] = sources
    return out


#: The ``[knots]`` table of a species file (branching, :mod:`woodgen.simulation.knots`):
#: TOML key -> (name in :func:`load_knots`, factor to SI, plausible SI range).
KNOT_FIELDS = {
    "whorl_spacing_cm": ("whorl_spacing", 0.01, (0.0, 2.0)),
    "branches_per_whorl": ("branches_per_whorl", 1.0, (0.0, 12.0)),
    "scattered_per_m": ("scattered_per_m", 1.0, (0.0, 30.0)),
    "branch_diameter_cm": ("diameter", 0.01, (0.002, 0.15)),
    "branch_diameter_cv": ("diameter_cv", 1.0, (0.0, 1.0)),
    "insertion_angle_deg": ("insertion_angle", math.pi / 180.0, (math.radians(20), math.radians(90))),
    "branch_life_years": ("life_years", 1.0, (1.0, 200.0)),
    "occlusion_years": ("occlusion_years", 1.0, (0.0, 200.0)),
}


@lru_cache(maxsize=None)
def load_knots(key: str) -> dict:
    """The branching figures of a bundled species (its ``[knots]`` table), SI:
    ``arrangement`` ('whorl' or 'scattered'), ``whorl_spacing`` (m, a year's height
    growth), ``branches_per_whorl``, ``scattered_per_m`` (branches per m outside
    whorls), ``diameter`` (m), ``diameter_cv``, ``insertion_angle`` (radians from the
    stem axis), ``life_years``, ``occlusion_years``, and ``sources``. Raises
    :class:`WoodgenError` naming the file for a missing or unsourced figure or one
    outside its plausible range."""
    origin, table = _species_table(key, "knots", "branching")
    arr = table.get("arrangement")
    arr = arr.get("value") if isinstance(arr, dict) else arr
    if arr not in ("whorl", "scattered"):
        raise WoodgenError(f"{origin}: knots 'arrangement' must be 'whorl' or 'scattered', got {arr!r}")
    out, sources = _table_figures(table, KNOT_FIELDS, "knots", origin)
    out["arrangement"] = arr
    out["sources"] = sources
    return out


#: The ``[branch_stubs]`` table of a species file (:func:`woodgen.simulation.knots.branch_stubs`):
#: TOML key -> (name in :func:`load_stubs`, factor to SI, plausible SI range).
STUB_FIELDS = {
    "sound_stub_chance": ("sound_chance", 1.0, (0.0, 1.0)),
    "sound_stub_length_mm": ("sound_length", 1e-3, (0.0, 0.1)),
    "dead_stub_chance": ("dead_chance", 1.0, (0.0, 1.0)),
    "dead_stub_length_mm": ("dead_length", 1e-3, (0.0, 0.3)),
}


@lru_cache(maxsize=None)
def load_stubs(key: str) -> dict:
    """The branch stubs of a bundled species (its ``[branch_stubs]`` table), SI:
    ``sound_chance``, ``sound_length`` (m), ``dead_chance``, ``dead_length`` (m),
    and ``sources``; one :class:`WoodgenError` line for a missing, unsourced or
    implausible figure."""
    origin, table = _species_table(key, "branch_stubs", "branch stubs")
    out, sources = _table_figures(table, STUB_FIELDS, "branch_stubs", origin)
    out["sources"] = sources
    return out


#: The ``[bark]`` table of a species file (woodgen.simulation.bark, woodgen.mesh.bark,
#: woodgen.appearance.bark): numeric TOML key -> (name in :func:`load_bark`, factor to
#: SI, plausible SI range).
BARK_FIELDS = {
    "thickness_mm": ("thickness", 1e-3, (0.0005, 0.2)),
    "reference_diameter_cm": ("reference_diameter", 1e-2, (0.05, 3.0)),
    "piece_width_mm": ("piece_width", 1e-3, (0.005, 0.5)),
    "piece_length_mm": ("piece_length", 1e-3, (0.005, 3.0)),
    "fissure_width_mm": ("fissure_width", 1e-3, (0.0, 0.05)),
    "relief": ("relief", 1.0, (0.0, 1.0)),
    "moisture_resistance_s_per_m": ("moisture_resistance", 1.0, (0.0, 1e11)),
    "loosening_onset_years": ("loosening_onset", 1.0, (0.0, 200.0)),
    "loosening_time_years": ("loosening_time", 1.0, (0.01, 500.0)),
}
#: Bark pattern kinds: long fibrous strips (hinoki, sugi), plates between fissures
#: (pines, larch, spruce), long interlaced ridges (oak, Douglas fir).
BARK_PATTERNS = ("strips", "plates", "ridges")


@lru_cache(maxsize=None)
def load_bark(key: str) -> dict:
    """The bark figures of a bundled species (its ``[bark]`` table), SI: the
    :data:`BARK_FIELDS` names, ``colour`` and ``fissure_colour`` (sRGB hex),
    ``pattern`` (:data:`BARK_PATTERNS`), ``default`` ('on' or 'off') and ``sources``
    (TOML key -> source). Raises :class:`WoodgenError` naming the file for a missing
    or unsourced figure or one outside its plausible range."""
    origin, doc = _species_doc(key)
    return parse_bark(doc.get("bark"), origin)


def parse_bark(table, origin: str) -> dict:
    """:func:`load_bark` of a ``[bark]`` table already read (``origin`` names it in errors)."""
    if not isinstance(table, dict):
        raise WoodgenError(f"{origin}: missing the [bark] table")
    out, sources = {}, {}

    def entry_of(toml_key):
        entry = table.get(toml_key)
        if not isinstance(entry, dict) or "value" not in entry or not entry.get("source"):
            raise WoodgenError(f"{origin}: bark '{toml_key}' needs a value and a source")
        sources[toml_key] = str(entry["source"])
        return entry["value"]

    figures, numeric_sources = _table_figures(table, BARK_FIELDS, "bark", origin)
    out.update(figures)
    sources.update(numeric_sources)
    for toml_key in ("colour", "fissure_colour"):
        v = entry_of(toml_key)
        if not (isinstance(v, str) and len(v) == 7 and v[0] == "#"
                and all(c in "0123456789abcdefABCDEF" for c in v[1:])):
            raise WoodgenError(f"{origin}: bark '{toml_key}' must be an sRGB hex colour like '#7A4B36', got {v!r}")
        out[toml_key] = v.upper()
    pattern = entry_of("pattern")
    if pattern not in BARK_PATTERNS:
        raise WoodgenError(f"{origin}: bark 'pattern' must be one of {', '.join(BARK_PATTERNS)}, got {pattern!r}")
    out["pattern"] = pattern
    default = entry_of("default")
    if default not in ("on", "off"):
        raise WoodgenError(f"{origin}: bark 'default' must be 'on' or 'off', got {default!r}")
    out["default"] = default
    out["sources"] = sources
    return out
