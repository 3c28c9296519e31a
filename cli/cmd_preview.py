"""``woodgen preview``: draw the cross-section as a PNG.

Without ``--sheet`` it draws the green lattice (springs coloured by
earlywood/latewood and heartwood/sapwood). With ``--sheet K`` it runs the
simulation and draws a contact sheet of K Sections (first and last included):
cells coloured by wood, cracks in the thesis's three patterns, and with
``--moisture`` a moisture-content tint.
"""

from __future__ import annotations

import math

from .common import add_spec_flags, spec_from_args


#: Widest crack exaggeration ``--crack-scale`` takes (beyond it a crack covers the section).
MAX_CRACK_SCALE = 1000.0


def register(sub):
    p = sub.add_parser("preview", help="draw the cross-section lattice or a contact sheet of Sections (PNG)")
    add_spec_flags(p, only=("species", "diameter", "nodes", "seed", "ring_boundary_strength", "years",
                            "sections", "schedule", "climate", "emc"), preset=True)
    p.add_argument("-o", "--output", default="lattice.png", help="PNG to write")
    p.add_argument("--size", type=int, default=1200, help="image size (lattice) or panel size (sheet), pixels")
    p.add_argument("--sheet", type=int, default=None, metavar="K",
                   help="simulate and draw K Sections side by side")
    p.add_argument("--moisture", action="store_true", help="tint the sheet's cells by moisture content")
    p.add_argument("--crack-scale", type=float, default=1.0, help="draw crack widths this many times wider")
    p.set_defaults(func=run)


def run(args) -> int:
    from woodgen.simulation.lattice import lattice_for  # here, not at the top: `woodgen --help` stays light
    from woodgen.tools.preview import check_png_path, contact_sheet, draw_section, save_png
    from woodgen.errors import WoodgenError

    spec = spec_from_args(args)
    if args.size < 64 or args.size > 8192:
        raise WoodgenError(f"--size must be in [64, 8192], got {args.size}")
    if not (math.isfinite(args.crack_scale) and 0 < args.crack_scale <= MAX_CRACK_SCALE):
        raise WoodgenError(f"--crack-scale must be in (0, {MAX_CRACK_SCALE:g}], got {args.crack_scale:g}")
    check_png_path(args.output)
    if args.sheet is None:
        lat = lattice_for(spec)
        save_png(draw_section(lat, size=args.size), args.output)
        print(f"wrote {args.output} ({lat.n_nodes} nodes, {lat.n_springs} springs, {lat.n_rings} rings)")
        return 0
    if not 1 <= args.sheet <= 64:
        raise WoodgenError(f"--sheet must be in [1, 64], got {args.sheet}")
    from woodgen.simulation.run import simulate

    import numpy as np

    res = simulate(spec)
    n = spec.sections
    shown = sorted(set(int(round(x)) for x in np.linspace(0, n, args.sheet)))
    panel = min(args.size, 600) if args.size == 1200 else args.size
    img = contact_sheet(res, shown, panel=panel, moisture=args.moisture, crack_scale=args.crack_scale)
    save_png(img, args.output)
    last = res.states[-1]
    print(f"wrote {args.output} (Sections {', '.join(map(str, shown))}; {res.lattice.n_nodes} nodes, "
          f"{int(last.broken.sum())} broken springs, {len(last.cracks)} cracks)")
    return 0
