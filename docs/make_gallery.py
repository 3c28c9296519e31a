"""Render the README's gallery of woodgen's options: one captioned contact sheet a group.

Run it from the project root with woodgen's own Python and point it at a Python with
bpy (see ``woodgen render --help`` and ``/work/shared/tools/README.md``)::

    .venv/bin/python docs/make_gallery.py --blender-python /work/main/.venv-render/bin/python
    .venv/bin/python docs/make_gallery.py --groups rings      # one sheet only
    .venv/bin/python docs/make_gallery.py --list              # the table, nothing rendered
    .venv/bin/python docs/make_gallery.py --markdown          # docs/gallery.md's body

Everything is driven by :data:`ROWS`: one row a tile set (its group, a short name, the
``woodgen generate`` arguments, the views to render, a caption and, for a detail, a
zoom: the view rendered at twice the tile size and cropped around a point). To show a new
option, add a row; the sheet of its group is composed again and only the new row is
generated and rendered. Every asset is cached under ``--cache`` by its arguments and
a hash of woodgen's source (a change to woodgen's code re-renders everything, as
it should: the pictures would be stale); every tile by its asset, view and render
settings. Each row generates ONE static asset (``--age``) at the default log's
settings (hinoki in bark, 0.3 m x 1.0 m, 5 years, 10,000 nodes, 24 Sections, 2048 texels) with
only the row's flags changed. The sheets are written into ``docs/images/`` as
``gallery_<group>.png``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
IMAGES = ROOT / "docs" / "images"


@dataclass(frozen=True)
class Row:
    group: str
    name: str          # short title of the tile (bold line of its caption)
    args: tuple        # woodgen generate arguments (no -o)
    views: tuple       # any of hero, end, side
    caption: str       # what the tile shows: one line
    zoom: int = 1      # > 1: render zoom x the tile size and keep a part (a detail crop)
    at: tuple = (0.5, 0.5)  # with zoom: the crop's centre, fractions of the render's width, height

    @property
    def command(self) -> str:
        return "woodgen generate " + " ".join(shlex.quote(a) for a in self.args)


#: The groups: file stem, title, tiles a row of the sheet.
GROUPS = {
    "age": ("gallery_age", "The default log (hinoki 0.3 m x 1 m) at 0, 2.5 and 5 years", 2),
    "form": ("gallery_form", "Natural form: each option alone, strong, at 5 years", 3),
    "rings": ("gallery_rings", "Rings and pith: each option alone, fresh cut (0 years), end view", 3),
    "ends": ("gallery_ends", "End cuts: saw marks, fresh cut (0 years)", 3),
}

FRESH = ("--age", "0")
AGED = ("--age", "5")

#: The gallery. Values are strong on purpose (most at the top of their range) so a
#: 400x300 tile shows them; the defaults are the species' (hinoki.toml [form] and
#: [properties]: taper 0.9 cm/m middle log, ovality 1.03, sweep 0.3 cm/m, pith offset
#: 6 %, ring lobes 1.5 %, ring width CV 0.3, autocorrelation 0.6, age trend 2,
#: reaction wood 0.5).
ROWS = (
    # --- age: the default log ---------------------------------------------------
    Row("age", "0 years", FRESH, ("hero", "end"),
        "felled: planed-fresh colour, sapwood ring, no checks"),
    Row("age", "2.5 years", ("--age", "2.5"), ("hero", "end"),
        "greying side, first end checks and side checks"),
    Row("age", "5 years (default)", AGED, ("hero", "end"),
        "silver-grey, wider checks, darkened end grain"),
    # --- natural form (5 years, the default age) ----------------------------------
    Row("form", "default", AGED, ("side",),
        "middle log: taper 0.9 cm/m, ovality 1.03, sweep 0.3 cm/m"),
    Row("form", "taper", (*AGED, "--stem-position", "top", "--taper", "0.05"), ("side",),
        "top log, 5 cm/m: ends 0.32 m and 0.27 m across"),
    Row("form", "ovality", (*AGED, "--ovality", "1.3", "--ovality-angle", "0"), ("end",),
        "largest / smallest diameter 1.3, major axis up"),
    Row("form", "sweep", (*AGED, "--sweep", "0.03"), ("side",),
        "bow of 3 cm/m (the range's top): axis off by 3 cm"),
    Row("form", "butt flare", (*AGED, "--stem-position", "butt", "--flare", "0.4"), ("hero",),
        "butt log, +40 % radius at the felling cut"),
    Row("form", "angled end cut", (*AGED, "--end-angle", "15"), ("side",),
        "both ends cut 15 degrees off square"),
    # --- rings and pith (fresh end face, where they show) ------------------------------
    Row("rings", "default", FRESH, ("end",),
        "pith 6 % off centre, lobes 1.5 %, ring CV 0.3"),
    Row("rings", "pith offset", (*FRESH, "--pith-offset", "0.3", "--pith-angle", "90"), ("end",),
        "pith 30 % of the radius off centre (the range's top)"),
    Row("rings", "ring lobes", (*FRESH, "--ring-lobes", "0.08"), ("end",),
        "rings wavy by 8 % of the radius at the bark"),
    # a 2x crop of the outer rings, at=(0.62, 0.5), shows no lobing either (tried, left out):
    # Row("rings", "ring lobes, bark side", (*FRESH, "--ring-lobes", "0.08"), ("end",),
    #     "lobes 8 %: the outer rings at twice the size", zoom=2, at=(0.62, 0.5)),
    Row("rings", "even rings", (*FRESH, "--ring-width-cv", "0", "--ring-age-trend", "1"), ("end",),
        "no year-to-year variation, no age trend"),
    Row("rings", "variable rings", (*FRESH, "--ring-width-cv", "0.8", "--ring-autocorrelation", "0.9",
                                    "--ring-age-trend", "5"), ("end",),
        "ring CV 0.8, autocorr. 0.9, juvenile rings 5x wider"),
    Row("rings", "reaction wood", (*FRESH, "--reaction-wood", "1"), ("end",),
        "compression wood 1 (of 1) on the wide side, fresh"),
    Row("rings", "default, 5 y", AGED, ("end",),
        "5 years, reaction wood 0.5 (the default)"),
    Row("rings", "reaction wood 1, 5 y", (*AGED, "--reaction-wood", "1"), ("end",),
        "5 years, reaction wood 1: its shrinkage moves the checks"),
    # --- end cuts ----------------------------------------------------------------
    Row("ends", "circular saw (default)", FRESH, ("end",),
        "arcs of a circular saw blade"),
    Row("ends", "chainsaw", (*FRESH, "--end-marks", "chainsaw"), ("end",),
        "straight chainsaw grooves"),
    Row("ends", "no saw marks", (*FRESH, "--end-marks", "none"), ("end",),
        "a smooth cut: the reference for the two marks"),
    Row("ends", "circular saw, detail", FRESH, ("end",),
        "the centre of the end face at twice the size", zoom=2),
    Row("ends", "chainsaw, detail", (*FRESH, "--end-marks", "chainsaw"), ("end",),
        "the centre of the end face at twice the size", zoom=2),
    Row("ends", "no saw marks, detail", (*FRESH, "--end-marks", "none"), ("end",),
        "the centre of the end face at twice the size", zoom=2),
    # --- bark (on by default: the species' choice), peeled; the three patterns ---------
    Row("bark", "bark, fresh (default)", FRESH, ("hero", "side"),
        "hinoki's long fibrous strips, just felled"),
    Row("bark", "bark, 5 years (default)", AGED, ("hero", "side"),
        "strips lifted, loosened and partly fallen; the bared wood greys"),
    Row("bark", "peeled, 5 years", (*AGED, "--bark", "off"), ("hero", "side"),
        "the debarked log (--no-bark, --bark peeled)"),
    Row("bark", "white oak ridges", ("--species", "white_oak", "--diameter", "0.45", "--length", "1.5",
                                     *FRESH), ("hero", "side"),
        "white oak 0.45 m x 1.5 m: interlaced ridges"),
    Row("bark", "Scots pine plates", ("--species", "scots_pine", *FRESH), ("hero", "side"),
        "Scots pine: plates between fissures"),
    # --- knots, branch stubs and the arris ------------------------------------------------
    Row("knots", "knots and stubs", ("--species", "norway_spruce", *AGED, "--bark", "off"), ("side", "end"),
        "Norway spruce, peeled: whorls of knots, branch stubs, checks at knots"),
    Row("knots", "no knots", ("--species", "norway_spruce", *AGED, "--bark", "off", "--knots", "off"), ("side",),
        "the same log without knots: a clear log"),
    Row("knots", "stubs through bark", ("--species", "norway_spruce", *FRESH), ("hero",),
        "the spruce in its bark, fresh: stubs stand out of the bark"),
    Row("knots", "no stubs", ("--species", "norway_spruce", *AGED, "--bark", "off", "--branch-stubs", "off"),
        ("side",), "knots flush with the side: limbed close"),
    Row("knots", "rounded arris, 10 years", ("--years", "10", "--age", "10", "--bark", "off", "--arris-rate", "1"),
        ("hero",), "end edges rounded in the mesh, 1 mm a year"),
)
GROUPS["bark"] = ("gallery_bark", "Bark: fresh, aged and peeled; strips, ridges and plates", 2)
GROUPS["knots"] = ("gallery_knots", "Knots, branch stubs and the rounded arris", 3)

RENDER = {"samples": 12, "res": (400, 300), "seed": 0}


# --- cache keys ---------------------------------------------------------------


def code_hash() -> str:
    """sha256 of the source and data of woodgen and its CLI (the renderer's Blender
    script included)."""
    import woodgen
    import woodgen_cli

    h = hashlib.sha256()
    for mod in (woodgen, woodgen_cli):
        pkg = Path(mod.__file__).resolve().parent
        for p in sorted(pkg.rglob("*")):
            if p.is_file() and p.suffix in (".py", ".toml", ".json", ".mjs") and "__pycache__" not in p.parts:
                h.update(f"{mod.__name__}/{p.relative_to(pkg)}".encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def asset_key(row: Row, code: str) -> str:
    return hashlib.sha256(json.dumps([list(row.args), code]).encode()).hexdigest()[:16]


def tile_key(akey: str, view: str, zoom: int = 1, at=(0.5, 0.5)) -> str:
    settings = [akey, view, RENDER["samples"], list(RENDER["res"]), RENDER["seed"]]
    if zoom != 1:  # zoom 1: the keys of before
        settings.append(zoom if tuple(at) == (0.5, 0.5) else [zoom, list(at)])
    return hashlib.sha256(json.dumps(settings).encode()).hexdigest()[:16]


def row_tiles(row: Row, tiles: Path, code: str):
    """[(view, tile path)] of a row."""
    k = asset_key(row, code)
    return [(v, tiles / f"{tile_key(k, v, row.zoom, row.at)}.png") for v in row.views]


# --- work ---------------------------------------------------------------------


def parse_generate(args):
    """The CLI's own parse of ``woodgen generate ARGS``: (Spec, age, section).
    Raises the CLI's UsageError / WoodgenError on a flag or value it refuses."""
    from woodgen.pipeline import check_static
    from woodgen_cli.common import spec_from_args
    from woodgen_cli.main import build_parser

    ns = build_parser().parse_args(["generate", *args])
    spec = spec_from_args(ns)
    check_static(spec, ns.section, ns.age)
    return spec, ns.age, ns.section


def generate(row: Row, out: Path, log) -> float:
    from woodgen_cli.main import main

    t0 = time.time()
    rc = main(["generate", *row.args, "-o", str(out), "-q"])
    if rc != 0:
        raise SystemExit(f"make_gallery: {row.command} failed (exit {rc})")
    dt = time.time() - t0
    log(f"generated {row.group}/{row.name}: {dt:.1f} s")
    return dt


def render(jobs, cache: Path, python, log) -> float:
    """jobs: [(asset path, view, zoom, at, tile path)] -> tiles, one Blender run a view and zoom."""
    from PIL import Image

    from woodgen.tools.render import read_layout, render_sheet

    t0 = time.time()
    by_view = {}
    for asset, view, zoom, at, tile in jobs:
        by_view.setdefault((view, zoom), []).append((asset, at, tile))
    tw, th = RENDER["res"]
    for (view, zoom), items in by_view.items():
        assets = list(dict.fromkeys(a for a, _, _ in items))
        sheet = cache / f"sheet_{view}_{zoom}.png"
        t1 = time.time()
        render_sheet(assets, sheet, frames="first", views=view, python=python,
                     samples=RENDER["samples"], res=(tw * zoom, th * zoom), seed=RENDER["seed"],
                     progress=lambda line: log("  " + line.strip()))
        layout = read_layout(sheet)
        boxes = {t["asset"]: t["box"] for t in layout["tiles"]}
        with Image.open(sheet) as img:
            for asset, at, tile in items:
                x, y, w, h = boxes[Path(asset).name]
                cx = min(max(round(at[0] * w - tw / 2), 0), w - tw)
                cy = min(max(round(at[1] * h - th / 2), 0), h - th)
                x, y, w, h = x + cx, y + cy, tw, th
                part = tile.with_suffix(".part.png")
                img.crop((x, y, x + w, y + h)).save(part)
                os.replace(part, tile)
        sheet.unlink()
        log(f"rendered {len(assets)} {view} tile(s), zoom {zoom}: {time.time() - t1:.1f} s")
    return time.time() - t0


def font(size, bold=False, mono=False):
    from PIL import ImageFont

    name = "DejaVuSansMono.ttf" if mono else ("DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf")
    try:
        return ImageFont.truetype(name, size)
    except OSError:
        return ImageFont.load_default()


def clip(draw, text, fnt, width):
    while text and draw.textlength(text, font=fnt) > width:
        text = text[:-2] + "…"
    return text


def compose(group: str, tiles, out: Path) -> tuple:
    """tiles: [(row, view, png)] -> one captioned sheet at ``out`` (PNG, palette)."""
    from PIL import Image, ImageDraw

    stem, title, cols = GROUPS[group]
    tw, th = RENDER["res"]
    pad, cap, head = 6, 52, 30
    rows = -(-len(tiles) // cols)
    width = cols * (tw + pad) + pad
    sheet = Image.new("RGB", (width, head + rows * (th + cap + pad)), (26, 26, 30))
    draw = ImageDraw.Draw(sheet)
    f_title, f1, f2, f3 = font(15, True), font(13, True), font(12), font(10, mono=True)
    draw.text((pad, 7), clip(draw, f"{title}  |  Blender Cycles, {RENDER['samples']} spp, "
                                   f"{tw}x{th}", f_title, width - 2 * pad),
              font=f_title, fill=(240,) * 3)
    for i, (row, view, png) in enumerate(tiles):
        r, c = divmod(i, cols)
        x, y = pad + c * (tw + pad), head + r * (th + cap + pad)
        with Image.open(png) as img:
            sheet.paste(img.convert("RGB"), (x, y))
        where = f"{view}, {row.zoom}x crop" if row.zoom != 1 else view
        draw.text((x + 2, y + th + 3), clip(draw, f"{row.name} · {where}", f1, tw - 4), font=f1,
                  fill=(235,) * 3)
        draw.text((x + 2, y + th + 19), clip(draw, row.caption, f2, tw - 4), font=f2, fill=(200,) * 3)
        flags = " ".join(row.args) or "(defaults)"
        draw.text((x + 2, y + th + 36), clip(draw, flags, f3, tw - 4), font=f3, fill=(150,) * 3)
    # 256 colours: the renders are smooth shades of a few hues; keeps a sheet under ~600 KB
    small = sheet.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.FLOYDSTEINBERG)
    part = out.with_suffix(".part.png")
    small.save(part, optimize=True)
    os.replace(part, out)
    return sheet.size, out.stat().st_size


def markdown() -> str:
    lines = []
    for group, (stem, title, _) in GROUPS.items():
        rows = [r for r in ROWS if r.group == group]
        if not rows:
            continue
        lines += [f"### {title}", "", f"![{title}](images/{stem}.png)", "",
                  "| tile | command | what it shows |", "|---|---|---|"]
        for r in rows:
            crop = f", {r.zoom}x crop" if r.zoom != 1 else ""
            lines.append(f"| {r.name} ({', '.join(r.views)}{crop}) | `{r.command}` | {r.caption} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--blender-python", default=os.environ.get("WOODGEN_BPY_PYTHON"),
                    help="a Python with bpy==5.0.1 and pillow (default $WOODGEN_BPY_PYTHON)")
    ap.add_argument("--groups", default=",".join(GROUPS), help="comma-separated groups to make")
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
                    / "woodgen-gallery", help="assets and tiles kept between runs")
    ap.add_argument("--out", type=Path, default=IMAGES, help="folder of the sheets")
    ap.add_argument("--list", action="store_true", help="print the rows and their cache state; render nothing")
    ap.add_argument("--markdown", action="store_true", help="print the gallery's markdown tables")
    a = ap.parse_args(argv)
    if a.markdown:
        print(markdown())
        return 0
    groups = [g.strip() for g in a.groups.split(",") if g.strip()]
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        ap.error(f"unknown group(s) {', '.join(unknown)}; choose from {', '.join(GROUPS)}")
    rows = [r for r in ROWS if r.group in groups]
    for r in rows:  # every row's flags before any work
        parse_generate(r.args)

    code = code_hash()
    assets, tiles = a.cache / "assets", a.cache / "tiles"
    if a.list:
        for r in rows:
            state = "cached" if all(t.is_file() for _, t in row_tiles(r, tiles, code)) else "to render"
            print(f"{r.group:6} {r.name:24} {','.join(r.views):9} {state:9} {r.command}")
        return 0
    assets.mkdir(parents=True, exist_ok=True)
    tiles.mkdir(parents=True, exist_ok=True)
    log = lambda msg: print(msg, flush=True)  # noqa: E731
    t0 = time.time()
    t_gen = 0.0
    jobs = []
    for r in rows:
        k = asset_key(r, code)
        missing = [(v, t) for v, t in row_tiles(r, tiles, code) if not t.is_file()]
        if not missing:
            continue
        path = assets / f"{k}.usdc"
        if not path.is_file():
            t_gen += generate(r, path, log)
        jobs += [(path, v, r.zoom, tuple(r.at), t) for v, t in missing]
    jobs = list(dict.fromkeys(jobs))
    t_ren = render(jobs, a.cache, a.blender_python, log) if jobs else 0.0
    a.out.mkdir(parents=True, exist_ok=True)
    for g in groups:
        gt = [(r, v, t) for r in ROWS if r.group == g for v, t in row_tiles(r, tiles, code)]
        if not gt:
            continue
        out = a.out / f"{GROUPS[g][0]}.png"
        size, nbytes = compose(g, gt, out)
        log(f"wrote {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}: "
            f"{size[0]}x{size[1]}, {nbytes / 1e3:.0f} KB, {len(gt)} tiles")
    log(f"total {time.time() - t0:.0f} s (generate {t_gen:.0f} s, render {t_ren:.0f} s, "
        f"{len(jobs)} new tiles)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
