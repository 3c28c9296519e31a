"""Options shared by several subcommands: one definition, one spec builder."""

from __future__ import annotations

import argparse

from woodgen.spec import Spec, load_preset

#: flag -> (Spec field, type, help)
SPEC_FLAGS = {
    "--species": ("species", str, "species key (see `woodgen species`)"),
    "--diameter": ("diameter", float, "log diameter, m"),
    "--length": ("length", float, "log length, m"),
    "--years": ("years", float, "years outdoors since felling"),
    "--sections": ("sections", int, "number of time steps (Sections)"),
    "--nodes": ("nodes", int, "lattice node budget (2,000 to 1,000,000)"),
    "--seed": ("seed", int, "random seed"),
    "--schedule": ("schedule", str, "drying schedule: moisture (default) or thesis"),
    "--climate": ("climate", str, "climate: temperate, humid, dry, constant"),
    "--emc": ("emc", float, "mean equilibrium moisture content of the air, fraction"),
    "--ring-boundary-strength": ("ring_boundary_strength", float,
                                 "strength factor of ring boundaries (1 sound, <1 ring shakes)"),
    "--fracture": ("fracture", str, "fracture law: cohesive (softening, default) or brittle (thesis)"),
    "--topology": ("topology", str, "mesh topology over time: stable (default: one mesh, points moved) or varying"),
    "--segments": ("segments", int, "outline segments of the extruded section"),
    "--up-axis": ("up_axis", str, "USD up axis: Y or Z"),
    "--meters-per-unit": ("meters_per_unit", float, "USD metersPerUnit (1.0 or 0.01)"),
    "--age-variants": ("age_variants", str, "comma-separated ages (years) for the USD age variant set"),
    "--frames-per-section": ("frames_per_section", int,
                             "playback frames per Section at 24 fps, USD and glTF (default 12)"),
    "--layout": ("layout", str, "USD layout: single or payload"),
    "--gltf-mode": ("gltf_mode", str, "glTF animation: nodes (one per Section) or morph (targets)"),
    "--gltf-compression": ("gltf_compression", str,
                           "glTF geometry: draco (default; Blender reads it), meshopt or none"),
    "--texture-size": ("texture_size", int,
                       "edge of baked textures, pixels (power of two, 64-8192; default 2048)"),
    "--lods": ("lods", lambda v: _lods(v),
               "levels of detail, 1-4 (full, 1/4, 1/16, a few hundred triangles) or none (default)"),
    # stem form and ends (woodgen.mesh.form); unset: the species' figures
    "--stem-position": ("stem_position", str, "which log of the stem: butt (flares), middle (default) or top"),
    "--taper": ("taper", float, "diameter loss, m per m of length (default: the species' for the stem position)"),
    "--ovality": ("ovality", float, "largest / smallest diameter, >= 1 (default: the species')"),
    "--ovality-angle": ("ovality_angle", float, "degrees of the major axis from up (default: seeded)"),
    "--sweep": ("sweep", float, "bow: largest offset of the axis, m per m of length (default: the species')"),
    "--flare": ("flare", float, "butt logs: extra radius at the butt end, fraction (default: the species')"),
    "--end-angle": ("end_angle", float, "degrees off square of each end cut (default 0)"),
    "--end-marks": ("end_marks", str, "saw marks on the end faces: circular (default), chainsaw or none"),
}
#: Arris rounded in the mesh with age (woodgen.mesh.arris).
SPEC_FLAGS.update({
    "--arris-rate": ("arris_rate", lambda v: _arris_rate(v),
                     "end edges rounded in the mesh: radius growth, mm per year, or 'species' "
                     "(5 x the species' erosion rate); default 0, square"),
})
#: Growth rings (woodgen.simulation.growth); unset: the species' figure.
SPEC_FLAGS.update({
    "--ring-width-cv": ("ring_width_cv", float, "year-to-year CV of ring width (0-0.8)"),
    "--ring-autocorrelation": ("ring_autocorrelation", float,
                               "lag-1 autocorrelation of ring widths (-0.5 to 0.95)"),
    "--ring-age-trend": ("ring_age_trend", float, "first rings' width over the last rings' (1-5)"),
    "--pith-offset": ("pith_offset", float, "pith off the centre, fraction of the radius (0-0.3)"),
    "--pith-angle": ("pith_angle", float, "direction of the pith from the centre, degrees (default seeded)"),
    "--ring-lobes": ("ring_lobes", float, "lobes of the rings at the bark, fraction of the radius (0-0.08)"),
    "--reaction-wood": ("reaction_wood", float, "reaction wood on the wide side, 0 (none) to 1"),
})
#: Knots (woodgen.simulation.knots); unset: the species' branching.
SPEC_FLAGS.update({
    "--knots": ("knots", str, "branch knots: on (default) or off"),
    "--knot-density": ("knot_density", float, "factor on the species' branches per whorl / per m (0-5; 0: none)"),
    "--knot-size": ("knot_size", float, "factor on the species' branch diameter (0.2-3)"),
})
#: Branch stubs (woodgen.simulation.knots.branch_stubs): ``--branch-stubs species|off|<mm>``
#: sets ``branch_stubs`` and, for a length, ``branch_stub_length`` (:func:`_branch_stubs`).
STUB_FLAG_FIELDS = ("branch_stubs", "branch_stub_length")
#: Bark (woodgen.simulation.bark, woodgen.mesh.bark); unset: the species' figures.
#: ``--bark`` alone is 'on' and ``--no-bark`` 'off' (:func:`add_spec_flags`).
SPEC_FLAGS.update({
    "--bark-thickness": ("bark_thickness", float, "single bark thickness, m (default: the species' at this diameter)"),
    "--bark-pattern": ("bark_pattern", str, "bark pattern: strips, plates or ridges (default: the species')"),
    "--bark-loosening-time": ("bark_loosening_time", float,
                              "years for the attached bark area to fall by e after the onset (default: the species')"),
})
#: Spec fields of the flag pair --bark [auto|on|off|peeled] / --no-bark.
BARK_FLAG_FIELDS = ("bark",)


def _arris_rate(value: str):
    """``--arris-rate``: 'species' is None (the species' rate); a number as such;
    anything else is passed on as given, for the spec's one-line error."""
    text = value.strip().lower()
    if text == "species":
        return None
    try:
        return float(text)
    except ValueError:
        return value


def _branch_stubs(value: str) -> dict:
    """``--branch-stubs``: 'species' or 'off' as such; a number is a stub length in
    mm for every knot on the side; anything else is passed on as given, for the
    spec's one-line error."""
    text = value.strip().lower()
    try:
        return {"branch_stubs": "species", "branch_stub_length": float(text) * 1e-3}
    except ValueError:
        return {"branch_stubs": value}


def _lods(value: str):
    """``--lods``: 'none' is 1 (the full mesh only); a whole number as such; anything
    else is passed on as given, for the spec's one-line error."""
    text = value.strip().lower()
    if text == "none":
        return 1
    return int(text) if text.isdigit() else value


def add_spec_flags(parser: argparse.ArgumentParser, only: tuple[str, ...] | None = None,
                   preset: bool = False) -> None:
    """Add the spec flags (all, or those named in ``only``), default None = unset."""
    if preset:
        parser.add_argument("preset", nargs="?", help="TOML preset (see samples/)")
    for flag, (dest, typ, help_) in SPEC_FLAGS.items():
        if only is None or dest in only:
            parser.add_argument(flag, dest=dest, type=typ, default=None, help=help_)
    if only is None or "bark" in only:
        group = parser.add_argument_group("bark")
        group.add_argument("--bark", dest="bark", nargs="?", const="on", default=None,
                           help="bark on the log: auto (the default: the species' choice, on for every bundled species), "
                                "on (the flag alone), off or peeled (a debarked log, wood only)")
        group.add_argument("--no-bark", dest="bark", action="store_const", const="off",
                           help="a debarked log (as --bark off)")
    if only is None or "branch_stubs" in only:
        parser.add_argument("--branch-stubs", dest="branch_stubs_flag", type=_branch_stubs, default=None,
                            metavar="species|off|MM",
                            help="branch stubs where knots reach the side: species (default: the species' "
                                 "chance and length), off, or a length in mm for every knot on the side")


def add_fast_flag(parser: argparse.ArgumentParser) -> None:
    from woodgen.spec import FAST

    parser.add_argument("--fast", action="store_true",
                        help="look development: at most " + ", ".join(
                            f"{v:,} {k.replace('_', ' ')}" for k, v in FAST.items())
                        + " (flags given still win)")


def spec_from_args(args: argparse.Namespace, base: Spec | None = None) -> Spec:
    """Preset (if given) or ``base`` or defaults, overridden by every flag that was
    set; with ``--fast`` (:func:`woodgen.spec.fast`) between the two."""
    overrides = {dest: getattr(args, dest) for _, (dest, _, _) in SPEC_FLAGS.items()
                 if getattr(args, dest, None) is not None}
    for dest in BARK_FLAG_FIELDS:
        if getattr(args, dest, None) is not None:
            overrides[dest] = getattr(args, dest)
    if getattr(args, "branch_stubs_flag", None) is not None:
        overrides.update(args.branch_stubs_flag)
    preset = getattr(args, "preset", None)
    if getattr(args, "fast", False):
        from woodgen.spec import fast

        return fast(load_preset(preset) if preset else (base or Spec())).replace(**overrides)
    if preset:
        return load_preset(preset, **overrides)
    return (base or Spec()).replace(**overrides)
