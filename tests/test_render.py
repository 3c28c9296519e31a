"""`woodgen render`: a contact sheet through Blender Cycles, measured with numpy.

The rendering tests need a Python with bpy (``$WOODGEN_BPY_PYTHON``; ``.ci/run``
makes one) and are skipped without it. The error paths run everywhere.
"""

import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import woodgen
from woodgen.pipeline import generate
from woodgen_cli.main import main

pytestmark = pytest.mark.slow  # Blender renders: seconds each

BPY_PYTHON = os.environ.get("WOODGEN_BPY_PYTHON") or (
    sys.executable if importlib.util.find_spec("bpy") else None)
BPY_PYTHON = BPY_PYTHON and os.path.abspath(os.path.expanduser(BPY_PYTHON))
needs_bpy = pytest.mark.skipif(
    not BPY_PYTHON, reason="no Python with bpy: set WOODGEN_BPY_PYTHON to one "
                           "(python3.11 -m venv .venv-render && .venv-render/bin/pip install bpy==5.0.1 pillow)")

FRAMES = "first,mid,last"
VIEWS = "end,side"
RES = (200, 150)  # small, but a crack on the end face still covers tens of pixels
LUMA = np.array([0.2126, 0.7152, 0.0722])


@pytest.fixture(scope="module")
def asset(tmp_path_factory):
    """A small aged log: 2,000 nodes, 4 Sections over 3 years (time codes 0-4).
    Debarked: the tiles measure the bare wood's greying and checks, and the label
    masks colour side, end grain and crack only (bark, label 3, renders black)."""
    out = tmp_path_factory.mktemp("asset") / "a.usdc"
    generate(woodgen.Spec(nodes=2000, sections=4, years=3, segments=64, seed=1, texture_size=512, bark="off"),
             [out, out.with_suffix(".glb")])
    return out


@pytest.fixture(scope="module")
def sheet(asset, tmp_path_factory):
    """One render through the CLI: 3 frames x (end, side), with label masks."""
    if not BPY_PYTHON:
        pytest.skip("no Python with bpy")
    folder = tmp_path_factory.mktemp("sheet")
    out, masks = folder / "sheet.png", tmp_path_factory.mktemp("masks")
    argv = ["render", str(asset), "-o", str(out), "--frames", FRAMES, "--views", VIEWS,
            "--res", f"{RES[0]}x{RES[1]}", "--samples", "4", "--masks", str(masks),
            "--blender-python", BPY_PYTHON, "-q"]
    assert main(argv) == 0
    from PIL import Image

    from woodgen.tools.render import read_layout

    img = np.asarray(Image.open(out).convert("RGB"), dtype=float)
    return {"path": out, "folder": folder, "layout": read_layout(out), "img": img}


def tile(sheet, t):
    x, y, w, h = t["box"]
    return sheet["img"][y:y + h, x:x + w] @ LUMA


def labels(t):
    """The tile's label picture -> boolean masks (side, end grain, crack)."""
    from PIL import Image

    m = np.asarray(Image.open(t["mask"]).convert("RGB"), dtype=int)
    hi, lo = m > 160, m < 60
    side = hi[..., 0] & lo[..., 1] & lo[..., 2]
    end = lo[..., 0] & hi[..., 1] & lo[..., 2]
    crack = lo[..., 0] & lo[..., 1] & hi[..., 2]
    return side, end, crack


def frames(sheet):
    """The sheet's frames (first, mid, last), as the renderer resolved them."""
    return list(dict.fromkeys(t["frame"] for t in sheet["layout"]["tiles"]))


def pick(sheet, view, which):
    """The tile of ``view`` at the sheet's frame number ``which`` (0 first, -1 last)."""
    frame = frames(sheet)[which]
    return next(t for t in sheet["layout"]["tiles"] if t["view"] == view and t["frame"] == frame)


@needs_bpy
def test_sheet_layout(sheet):
    lay = sheet["layout"]
    first, mid, last = frames(sheet)  # the stage's start, middle and end time codes
    assert first == 0 and first < mid < last and mid == last // 2
    assert [(t["frame"], t["view"]) for t in lay["tiles"]] == [
        (f, v) for f in (first, mid, last) for v in ("end", "side")]
    ages = [t["age"] for t in lay["tiles"]][::2]  # woodgen:ageYears at those time codes
    assert ages[0] == 0.0 and 0 < ages[1] < ages[2] and ages[2] == pytest.approx(3.0)
    assert lay["res"] == list(RES) and lay["samples"] == 4 and lay["seed"] == 0
    assert lay["cols"] == 2 and all(t["box"][2:] == list(RES) for t in lay["tiles"])
    h, w, _ = sheet["img"].shape
    assert all(x + tw <= w and y + th <= h for x, y, tw, th in (t["box"] for t in lay["tiles"]))
    assert [p.name for p in sheet["folder"].iterdir()] == ["sheet.png"]  # no temporary left
    for t in lay["tiles"]:  # each tile is a picture of a log, not the background alone
        side, end, _ = labels(t)
        assert (side | end).mean() > 0.15, t


@needs_bpy
def test_end_face_not_uniform(sheet):
    """Over the end face the luminance varies:
    heartwood/sapwood colour and shrinkage relief when fresh, crack shading when old."""
    from scipy import ndimage

    for frame in (0, -1):
        t = pick(sheet, "end", frame)
        _, end, crack = labels(t)  # the face: end grain and the cracks in it, 2 px off its rim
        inner = ndimage.binary_erosion(ndimage.binary_fill_holes(end | crack), iterations=2)
        assert inner.sum() > 0.25 * inner.size  # the end view is mostly end face
        lum = tile(sheet, t)[inner]
        print(f"end face frame {frame}: {inner.sum()} px, luminance std {lum.std():.2f}, "
              f"p5-p95 {np.percentile(lum, 95) - np.percentile(lum, 5):.1f}")
        assert lum.std() > 2.0
        assert np.percentile(lum, 95) - np.percentile(lum, 5) > 6.0


@needs_bpy
def test_cracks_darker_than_wood_around(sheet):
    """At 3 years the end face has cracks: the pixels that see a crack wall are darker
    than the end grain within 2 px of them, and darker than the face's median."""
    from scipy import ndimage

    t = pick(sheet, "end", -1)
    _, end, crack = labels(t)
    lum = tile(sheet, t)
    ring = ndimage.binary_dilation(crack, iterations=2) & ~crack & end
    print(f"crack px {crack.sum()}: luminance {lum[crack].mean():.1f}, "
          f"end grain around {lum[ring].mean():.1f}, end face median {np.median(lum[end]):.1f}")
    assert crack.sum() >= 10
    assert lum[crack].mean() < lum[ring].mean() - 3.0
    assert np.percentile(lum[crack], 25) < np.median(lum[end]) - 5.0
    _, end0, crack0 = labels(pick(sheet, "end", 0))
    assert crack0.sum() < crack.sum()  # fresh wood has (next to) no open cracks


@needs_bpy
def test_ages_differ(sheet):
    """Tiles of different ages differ: the log greys and checks."""
    for view in ("end", "side"):
        first, mid, last = (tile(sheet, pick(sheet, view, f)) for f in (0, 1, 2))
        d_first_last = np.abs(first - last).mean()
        d_first_mid = np.abs(first - mid).mean()
        print(f"{view}: mean |first - last| {d_first_last:.1f}, |first - mid| {d_first_mid:.1f}")
        assert d_first_last > 8.0 and d_first_mid > 5.0
    # greying: the last end face is darker and less saturated than the first
    rgb = [sheet["img"][t["box"][1]:t["box"][1] + t["box"][3], t["box"][0]:t["box"][0] + t["box"][2]]
           for t in (pick(sheet, "end", 0), pick(sheet, "end", -1))]
    masks = [labels(pick(sheet, "end", f))[1] for f in (0, -1)]
    sat = [np.ptp(im[m], axis=1).mean() for im, m in zip(rgb, masks)]
    assert sat[1] < sat[0]


@needs_bpy
def test_library_call_repeatable(asset, tmp_path):
    """render_sheet() straight from Python, USD and glTF side by side (the glTF's
    Sections are Blender frames, its ages in asset.extras); the same seed gives the
    same picture."""
    from PIL import Image

    from woodgen.tools.render import read_layout, render_sheet

    glb = asset.with_suffix(".glb")
    outs = []
    for name in ("a.png", "b.png"):
        out = render_sheet([asset, glb], tmp_path / name, frames="last", views="hero", samples=2,
                           res=(96, 72), python=BPY_PYTHON)
        assert out == tmp_path / name
        outs.append(np.asarray(Image.open(out).convert("RGB"), dtype=int))
    tiles = read_layout(tmp_path / "a.png")["tiles"]
    assert [(t["asset"], t["view"]) for t in tiles] == [("a.usdc", "hero"), ("a.glb", "hero")]
    assert [t["age"] for t in tiles] == [pytest.approx(3.0)] * 2
    assert np.abs(outs[0] - outs[1]).max() <= 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png"]


# --- error paths: one line, exit 2, nothing written (no bpy needed) -----------


def one_error_line(capsys):
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("woodgen: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_no_bpy_python(asset, tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("WOODGEN_BPY_PYTHON", raising=False)
    monkeypatch.setattr("woodgen.tools.render._bpy_importable", lambda: False)
    assert main(["render", str(asset), "-o", str(tmp_path / "s.png")]) == 2
    line = one_error_line(capsys)
    assert "pip install bpy==5.0.1" in line and "WOODGEN_BPY_PYTHON" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("python", ["/no/such/python", "__woodgen_python__"])
def test_blender_python_without_bpy(asset, tmp_path, capsys, python):
    """A path that is not there, or a Python that cannot import bpy (woodgen's own)."""
    python = sys.executable if python == "__woodgen_python__" else python
    if importlib.util.find_spec("bpy") and python == sys.executable:
        pytest.skip("this Python has bpy")
    assert main(["render", str(asset), "-o", str(tmp_path / "s.png"), "--blender-python", python]) == 2
    line = one_error_line(capsys)
    assert python in line and "bpy==5.0.1" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("case, expect", [
    ("out.jpg", ".png"),
    ("missing.usdc", "no such file"),
    ("notes.txt", "unknown asset type"),
    ("garbage.usdc", "cannot read it as USD"),
    ("garbage.glb", "cannot read it as glTF"),
    ("--views top", "choose from hero,end,side"),
    ("--res 10x5000", "[16, 4096]"),
    ("--frames first,soon", "--frames"),
    ("--samples 0", "--samples"),
    ("nodir/out.png", "does not exist"),
])
def test_bad_input(asset, tmp_path, monkeypatch, capsys, case, expect):
    """Rejected before Blender starts: WOODGEN_BPY_PYTHON points at a Python that
    would fail if it ever ran."""
    monkeypatch.setenv("WOODGEN_BPY_PYTHON", "/bin/false")
    (tmp_path / "garbage.usdc").write_bytes(b"\x00not usd" * 100)
    (tmp_path / "garbage.glb").write_bytes(b"nope")
    (tmp_path / "notes.txt").write_text("x")
    before = sorted(tmp_path.iterdir())
    src, out, extra = str(asset), str(tmp_path / "s.png"), []
    if case.startswith("--"):
        extra = case.split()
    elif case.endswith(".png") or case.endswith(".jpg"):
        out = str(tmp_path / case)
    else:
        src = str(tmp_path / case)
    assert main(["render", src, "-o", out, *extra]) == 2
    line = one_error_line(capsys)
    assert expect in line, line
    assert sorted(tmp_path.iterdir()) == before


def test_script_is_package_data():
    """The Blender script ships inside woodgen (not from ../shared)."""
    import importlib.resources

    script = importlib.resources.files("woodgen") / "data" / "render_blender.py"
    lines = [ln.strip() for ln in script.read_text().splitlines()]
    assert script.is_file() and not [ln for ln in lines if ln.startswith(("import woodgen", "from woodgen"))]
