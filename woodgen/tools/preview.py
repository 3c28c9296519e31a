"""PNG previews of the cross-section (Pillow).

- :func:`draw_section` draws the lattice's springs coloured by wood: earlywood and
  latewood bands in sapwood and heartwood tones, so a person can see the rings.
- :func:`draw_state` draws one simulated Section: the lattice cells (triangles)
  filled by wood in their deformed positions, optionally tinted by moisture
  content, and the cracks drawn with the thesis's three patterns (docs/method.md,
  step 8):

  1. one broken spring alone: the 4-point region spanned by the spring's two
     ends and the two points at its midpoint offset by +-width/2 across it;
  2. two adjacent broken springs: their cut points (midpoint +-width/2 along the
     spring's opening direction) joined by straight lines;
  3. three or more in a row: a band through the broken springs' midpoints whose
     half-width at each midpoint is width/2 across the crack, so it converges at
     the midpoints (not at the triangle centres) and tapers to the tip; side
     branches off the main path are drawn as pattern-1 cuts (half-size regions).

- :func:`contact_sheet` lays several Sections side by side with labels.

Widths are drawn to scale times ``crack_scale`` (at least one pixel wide).
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from ..simulation.lattice import Lattice

#: Spring colours (sRGB): (heartwood?, latewood?) -> colour.
WOOD_COLOURS = {
    (False, False): (236, 214, 170),  # sapwood earlywood
    (False, True): (190, 140, 80),    # sapwood latewood
    (True, False): (214, 160, 110),   # heartwood earlywood
    (True, True): (150, 85, 45),      # heartwood latewood
}
CRACK_COLOUR = (20, 12, 8)
#: Moisture overlay: dry (EMC) to green, blended over the wood colour.
WET_COLOUR = np.array([40, 90, 200], float)
BACKGROUND = (24, 24, 28)


def draw_section(lattice: Lattice, positions: np.ndarray | None = None, size: int = 1024,
                 mask: np.ndarray | None = None, background=BACKGROUND) -> Image.Image:
    """Draw the lattice (or a deformed state of it) as an RGB image.

    Parameters
    ----------
    lattice : Lattice
    positions : (N, 2) float64, optional
        Node positions to draw, m; default the lattice's Section-0 positions.
    size : int
        Width and height of the square image, pixels.
    mask : (M,) bool, optional
        Springs to draw (default all).
    """
    pos = lattice.positions if positions is None else np.asarray(positions, float)
    img = Image.new("RGB", (size, size), background)
    draw = ImageDraw.Draw(img)
    xy = to_pixels(pos, lattice.outer_radius, size)
    sp = lattice.springs if mask is None else lattice.springs[mask]
    i, j = sp[:, 0], sp[:, 1]
    hw = lattice.heartwood[i] & lattice.heartwood[j]
    lw = lattice.latewood[i] | lattice.latewood[j]
    for key, colour in WOOD_COLOURS.items():
        sel = (hw == key[0]) & (lw == key[1])
        segs = np.concatenate([xy[i[sel]], xy[j[sel]]], axis=1)
        for x0, y0, x1, y1 in segs.tolist():
            draw.line((x0, y0, x1, y1), fill=colour, width=1)
    return img


def _cell_colours(lattice: Lattice, moisture: np.ndarray | None, mc_range) -> np.ndarray:
    """(T, 3) uint8 fill colour of each triangle: wood by majority of its nodes,
    tinted towards WET_COLOUR by moisture content if given."""
    tri = lattice.triangles
    hw = lattice.heartwood[tri].sum(axis=1) >= 2
    lw = lattice.latewood[tri].sum(axis=1) >= 2
    col = np.zeros((len(tri), 3))
    for (h, l), c in WOOD_COLOURS.items():
        col[(hw == h) & (lw == l)] = c
    if moisture is not None:
        lo, hi = mc_range
        m = np.asarray(moisture, float)[tri].mean(axis=1)
        t = np.clip((m - lo) / max(hi - lo, 1e-9), 0.0, 1.0)[:, None] * 0.75
        col = col * (1.0 - t) + WET_COLOUR[None, :] * t
    return np.clip(col, 0, 255).astype(np.uint8)


def draw_state(lattice: Lattice, state, size: int = 600, moisture: bool = False,
               mc_range: tuple[float, float] | None = None, crack_scale: float = 1.0,
               background=BACKGROUND) -> Image.Image:
    """Draw one Section: cells by wood (optionally tinted by moisture) and cracks.

    Parameters
    ----------
    lattice : Lattice
    state : SectionState
    size : int
        Image width and height, pixels.
    moisture : bool
        Tint the cells by moisture content (if the state has a moisture field).
    mc_range : (float, float), optional
        Moisture contents mapped to no tint and full tint (default: 0.1 to the
        field's maximum).
    crack_scale : float
        Crack widths are drawn this many times their true size.
    """
    pos = np.asarray(state.positions, float)
    img = Image.new("RGB", (size, size), background)
    draw = ImageDraw.Draw(img)
    xy = to_pixels(pos, lattice.outer_radius, size)
    mc = state.moisture if (moisture and state.moisture is not None) else None
    if mc is not None and mc_range is None:
        mc_range = (0.10, float(np.max(mc)))
    cols = _cell_colours(lattice, mc, mc_range)
    for t, c in zip(lattice.triangles.tolist(), map(tuple, cols.tolist())):
        draw.polygon([tuple(xy[t[0]]), tuple(xy[t[1]]), tuple(xy[t[2]])], fill=c)
    scale = _scale(lattice.outer_radius, size) * crack_scale
    for crack in state.cracks:
        for poly in crack_polygons(lattice, crack, pos, state.opening, scale, xy):
            draw.polygon([tuple(p) for p in poly.tolist()], fill=CRACK_COLOUR)
    return img


def crack_polygons(lattice: Lattice, crack, pos: np.ndarray, opening: np.ndarray, scale: float,
                   xy: np.ndarray) -> list[np.ndarray]:
    """Pixel polygons of one crack by the thesis's three patterns (module docstring).

    ``pos`` (N, 2) deformed positions, m; ``opening`` (M,) widths, m; ``scale``
    pixels per metre of width; ``xy`` (N, 2) node pixel positions.
    """
    sp = lattice.springs
    half_min = 0.5  # pixels: keep every crack visible
    s = np.asarray(crack.springs)
    mids = 0.5 * (xy[sp[s, 0]] + xy[sp[s, 1]])
    w = np.maximum(0.5 * np.asarray(opening, float)[s] * scale, half_min)
    d = xy[sp[s, 1]] - xy[sp[s, 0]]
    n = d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
    perp = np.stack([-n[:, 1], n[:, 0]], axis=1)
    out = []
    if len(s) == 1:
        a, b = xy[sp[s[0], 0]], xy[sp[s[0], 1]]
        out.append(np.array([a, mids[0] + w[0] * perp[0], b, mids[0] - w[0] * perp[0]]))
        return out
    if len(s) == 2:
        out.append(np.array([mids[0] + w[0] * n[0], mids[1] + w[1] * n[1],
                             mids[1] - w[1] * n[1], mids[0] - w[0] * n[0]]))
        return out
    # pattern 3 along the main branch (the polyline), through the midpoints
    path = _path_springs(crack, s)
    pm = mids[path]
    pw = w[path]
    pw[-1] = half_min  # taper to the tip
    t = np.gradient(pm, axis=0) if len(pm) > 1 else np.zeros_like(pm)
    t /= np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-9)[:, None]
    nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
    left = pm + pw[:, None] * nrm
    right = pm - pw[:, None] * nrm
    out.append(np.concatenate([left, right[::-1]]))
    # side branches: each off-path spring as its own cut (pattern 1 region)
    off = np.setdiff1d(np.arange(len(s)), path)
    for k in off:
        a, b = xy[sp[s[k], 0]], xy[sp[s[k], 1]]
        out.append(np.array([0.5 * (a + mids[k]), mids[k] + w[k] * perp[k],
                             0.5 * (b + mids[k]), mids[k] - w[k] * perp[k]]))
    return out


def _path_springs(crack, s: np.ndarray) -> np.ndarray:
    """Indices into ``crack.springs`` of the polyline's springs (mouth to tip)."""
    path = getattr(crack, "path", None)
    if path is not None:
        return np.asarray(path)
    return np.arange(len(s))


def contact_sheet(result, sections: list[int] | None = None, panel: int = 480,
                  moisture: bool = False, crack_scale: float = 1.0, columns: int = 4) -> Image.Image:
    """Several Sections of a :class:`SimulationResult` side by side, labelled.

    Parameters
    ----------
    result : SimulationResult
    sections : list of int, optional
        Section indices to show (default: 4 evenly spaced, first and last included).
    panel : int
        Panel size, pixels.
    moisture : bool
        Moisture overlay (moisture schedule only).
    crack_scale : float
        Crack width exaggeration.
    columns : int
        Panels per row.
    """
    n_sec = len(result.states) - 1
    if sections is None:
        sections = sorted(set(int(round(x)) for x in np.linspace(0, n_sec, 4)))
    sections = [s for s in sections if 0 <= s <= n_sec]
    cols = min(columns, len(sections))
    rows = (len(sections) + cols - 1) // cols
    label_h = 22
    sheet = Image.new("RGB", (cols * panel, rows * (panel + label_h)), BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    mc_range = None
    if moisture and result.states[0].moisture is not None:
        mc_range = (0.10, float(np.max(result.states[0].moisture)))
    for k, s in enumerate(sections):
        st = result.states[s]
        img = draw_state(result.lattice, st, size=panel, moisture=moisture, mc_range=mc_range,
                         crack_scale=crack_scale)
        x0, y0 = (k % cols) * panel, (k // cols) * (panel + label_h)
        sheet.paste(img, (x0, y0 + label_h))
        widest = max((float(c.width.max()) for c in st.cracks if len(c.width)), default=0.0)
        text = (f"Section {s}  t={st.time:.2f} y  broken {int(st.broken.sum())}  "
                f"cracks {len(st.cracks)}  widest {widest * 1e3:.2f} mm")
        if st.moisture is not None:
            text += f"  MC {st.mc_mean * 100:.0f}%"
        draw.text((x0 + 6, y0 + 4), text, fill=(230, 230, 230))
    return sheet


def _scale(outer_radius: float, size: int, margin: float = 0.04) -> float:
    return (1.0 - 2 * margin) * size / (2.0 * outer_radius)


def to_pixels(pos: np.ndarray, outer_radius: float, size: int, margin: float = 0.04) -> np.ndarray:
    """Map section coordinates (m) to pixel coordinates (+y up on screen)."""
    scale = _scale(outer_radius, size, margin)
    pos = np.asarray(pos, float)
    out = np.empty_like(pos)
    out[:, 0] = size / 2 + pos[:, 0] * scale
    out[:, 1] = size / 2 - pos[:, 1] * scale
    return out


def check_png_path(path) -> None:
    """Raise :class:`~woodgen.errors.WoodgenError` unless ``path`` ends in ``.png``
    and its folder takes files (call before drawing or simulating)."""
    from pathlib import Path

    from ..errors import WoodgenError
    from ..io import check_writable

    if Path(path).suffix.lower() != ".png":
        raise WoodgenError(f"preview writes PNG: the output must end in .png, got {path}")
    check_writable(path)


def save_png(img: Image.Image, path) -> None:
    """Write a PNG atomically (temporary name in the same folder, then rename)."""
    from ..io import atomic_write

    check_png_path(path)
    with atomic_write(path) as tmp:
        img.save(tmp, format="PNG")
