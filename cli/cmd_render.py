"""``woodgen render ASSET... -o sheet.png``: a contact sheet through Blender Cycles.

Hero, end and side views of each asset at several frames (its ages), rendered on
the CPU by woodgen's Blender script in a Python that has bpy (``--blender-python``
or ``$WOODGEN_BPY_PYTHON``): see :mod:`woodgen.tools.render`.
"""

from __future__ import annotations

import sys
import time


def register(sub):
    from woodgen.export import READABLE
    from woodgen.tools.render import DEFAULT_RES, DEFAULT_SAMPLES

    p = sub.add_parser(
        "render", help="render assets into a contact sheet with Blender Cycles (PNG; needs bpy)",
        description="Render USD/glTF assets into one captioned contact sheet with Blender "
                    "Cycles on the CPU: one row per asset and frame, one column per view. "
                    "bpy runs in its own Python: --blender-python or $WOODGEN_BPY_PYTHON.")
    p.add_argument("assets", nargs="+", metavar="ASSET", help="/".join(READABLE))
    p.add_argument("-o", "--output", default="sheet.png", help="the sheet to write (.png)")
    p.add_argument("--frames", default="first,mid,last",
                   help="first, mid, last and/or frame numbers (USD time codes; glTF frames at 24 fps)")
    p.add_argument("--views", default="hero,end,side", help="any of hero, end, side")
    p.add_argument("--samples", type=int, default=DEFAULT_SAMPLES, help="Cycles samples per pixel")
    p.add_argument("--res", default=f"{DEFAULT_RES[0]}x{DEFAULT_RES[1]}", help="tile size WxH, pixels")
    p.add_argument("--seed", type=int, default=0, help="Cycles seed (the sheet is repeatable)")
    p.add_argument("--no-denoise", action="store_true", help="skip denoising")
    p.add_argument("--blender-python", metavar="PATH",
                   help="a Python with bpy==5.0.1 and pillow (default: $WOODGEN_BPY_PYTHON)")
    p.add_argument("--masks", metavar="DIR",
                   help="also write each tile's surface-label picture (side red, end green, crack blue)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args) -> int:
    from woodgen.tools.render import render_sheet

    t0 = time.time()
    tell = None if args.quiet else (lambda line: print(line, flush=True))
    out = render_sheet(args.assets, args.output, frames=args.frames, views=args.views,
                       samples=args.samples, res=args.res, seed=args.seed,
                       python=args.blender_python, denoise=not args.no_denoise,
                       masks=args.masks, progress=tell)
    if not args.quiet:
        print(f"wrote {out} in {time.time() - t0:.1f} s")
    sys.stdout.flush()
    return 0
