"""Render woodgen assets into one captioned contact sheet with Blender Cycles (CPU).

:func:`render_sheet` checks the assets, the output and the options here, in
woodgen's own environment, then runs woodgen's Blender script
(``woodgen/data/render_blender.py``) in a Python that has ``bpy``. bpy 5.0 needs
Python 3.11 and pins numpy 1.26, so it usually lives in a venv of its own::

    python3.11 -m venv ~/.woodgen-render && ~/.woodgen-render/bin/pip install bpy==5.0.1 pillow
    export WOODGEN_BPY_PYTHON=~/.woodgen-render/bin/python

That Python is, in order: the ``python`` argument (``--blender-python``), the
environment variable ``WOODGEN_BPY_PYTHON``, or the current interpreter if it can
import bpy. The sheet has one row per asset and frame and one column per view;
each tile is captioned with the asset, the time code (or glTF frame), the log's age
and the view. The PNG's ``woodgen:layout`` text chunk records every tile's box:
see :func:`read_layout`.
"""

from __future__ import annotations

import importlib.resources
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ..errors import WoodgenError
from ..export import READABLE
from ..io import atomic_write, check_writable

VIEWS = ("hero", "end", "side")
FRAMES = ("first", "mid", "last")
DEFAULT_SAMPLES = 16
DEFAULT_RES = (320, 240)
ENV_VAR = "WOODGEN_BPY_PYTHON"
INSTALL_HINT = ("python3.11 -m venv ~/.woodgen-render && ~/.woodgen-render/bin/pip install "
                "bpy==5.0.1 pillow, then set WOODGEN_BPY_PYTHON=~/.woodgen-render/bin/python")
MAX_TILES = 200


def render_sheet(assets, out, frames=FRAMES, views=VIEWS, samples=DEFAULT_SAMPLES,
                 res=DEFAULT_RES, seed=0, python=None, denoise=True, masks=None,
                 progress=None) -> Path:
    """Render ``assets`` (USD or glTF files) into one contact sheet PNG at ``out``.

    Parameters
    ----------
    assets : path or list of paths
        Files of a format woodgen reads (:data:`woodgen.export.READABLE`).
    out : path
        The sheet; must end in ``.png``. Written under a temporary name in the same
        folder and renamed into place.
    frames : str or list
        ``first``, ``mid``, ``last`` and/or frame numbers (USD: time codes; glTF:
        Blender frames at 24 fps), e.g. ``"first,mid,last"``.
    views : str or list
        Any of ``hero`` (three-quarter), ``end`` (onto the end face), ``side``.
    samples, res, seed
        Cycles samples per pixel, tile size ``(w, h)`` or ``"WxH"``, Cycles seed.
    python : path, optional
        A Python with bpy; else ``$WOODGEN_BPY_PYTHON``; else this interpreter.
    denoise : bool
        Denoise each tile (OpenImageDenoise when the build has it).
    masks : path, optional
        A folder to receive, for each tile, a label picture of the same view: pure
        red side, green end grain, blue crack, black background (from woodgen's
        ``surfaceLabel``). For measuring the picture; costs one 1-sample render a tile.
    progress : callable(str), optional
        Receives the renderer's one-line reports (one per tile).

    Raises
    ------
    WoodgenError
        A missing, unreadable or unknown asset; an output that is not a writable
        ``.png``; a bad option; no Python with bpy. Nothing is written then.
    """
    paths = [Path(a) for a in ([assets] if isinstance(assets, (str, os.PathLike)) else assets)]
    if not paths:
        raise WoodgenError("render: no asset given")
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise WoodgenError(f"{out}: the contact sheet is written as PNG; give a .png output")
    check_writable(out)
    frames = _frames(frames)
    views = _views(views)
    w, h = _res(res)
    samples = _int_in("samples", samples, 1, 4096)
    seed = _int_in("seed", seed, 0, 2**31 - 1)
    infos = [_asset_info(p) for p in paths]
    names = [p.name for p in paths]
    for info, p in zip(infos, paths):
        info["label"] = p.name if names.count(p.name) == 1 else str(p)
    if len(paths) * len(frames) * len(views) > MAX_TILES:
        raise WoodgenError(f"render: {len(paths) * len(frames) * len(views)} tiles asked for; "
                           f"at most {MAX_TILES}")
    exe = find_bpy_python(python)
    if masks is not None:
        masks = Path(masks)
        try:
            masks.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise WoodgenError(f"cannot create mask folder {masks}: {exc.strerror}") from None

    report = progress or (lambda line: None)
    debug = bool(os.environ.get("WOODGEN_DEBUG"))
    work = Path(tempfile.mkdtemp(prefix="woodgen-render-"))
    try:
        with atomic_write(out) as tmp, importlib.resources.as_file(
                importlib.resources.files("woodgen") / "data" / "render_blender.py") as script:
            job = {"assets": infos, "frames": frames, "views": views, "samples": samples,
                   "res": [w, h], "seed": seed, "denoise": bool(denoise),
                   "out": str(Path(tmp).resolve()), "work": str(work),
                   "masks": str(masks.resolve()) if masks is not None else None}
            (work / "job.json").write_text(json.dumps(job, indent=1))
            _run(exe, script, work / "job.json", report, work if debug else None)
            if not Path(tmp).is_file():
                raise RuntimeError(f"the renderer wrote no sheet (see {work / 'blender.log'})")
    finally:
        if not debug:
            shutil.rmtree(work, ignore_errors=True)
    return out


def read_layout(png) -> dict:
    """The layout a sheet records: ``tiles`` (each with ``box`` [x, y, w, h],
    ``asset``, ``frame``, ``age`` in years or None, ``view`` and, with masks,
    ``mask``), ``res``, ``samples``, ``seed``, ``blender``, ``denoiser``, ``cols``."""
    from PIL import Image

    try:
        with Image.open(png) as img:
            return json.loads(img.text["woodgen:layout"])
    except (OSError, KeyError, ValueError) as exc:
        raise WoodgenError(f"{png}: not a woodgen contact sheet ({exc})") from None


def find_bpy_python(python=None) -> str:
    """The Python to run Blender in: ``python``, else ``$WOODGEN_BPY_PYTHON``, else this
    interpreter if it can import bpy. Raises :class:`WoodgenError` naming how to
    install one."""
    if python:
        source, wanted = "--blender-python", str(python)
    elif os.environ.get(ENV_VAR):
        source, wanted = ENV_VAR, os.environ[ENV_VAR]
    elif _bpy_importable():
        return sys.executable
    else:
        raise WoodgenError(f"rendering needs a Python with bpy (Blender as a module) and none was "
                           f"found: {INSTALL_HINT} (or pass --blender-python)")
    wanted = os.path.expanduser(wanted)
    found = shutil.which(wanted) if os.sep not in wanted else (wanted if os.path.isfile(wanted) else None)
    if not found or not os.access(found, os.X_OK):
        raise WoodgenError(f"{source} {wanted}: no such executable; to make one: {INSTALL_HINT}")
    return os.path.abspath(found)  # not resolved: a venv's python is a symlink


def _bpy_importable() -> bool:
    """Whether this interpreter could import bpy (not imported here: it pins numpy)."""
    return importlib.util.find_spec("bpy") is not None


# --- checks ---------------------------------------------------------------------


def _asset_info(path: Path) -> dict:
    """Check one asset is there and readable; gather what the captions need (ages)."""
    ext = path.suffix.lower()
    if ext not in READABLE:
        raise WoodgenError(f"{path}: unknown asset type {ext or '(no extension)'!r}; "
                           f"want one of {' '.join(READABLE)}")
    if not path.exists():
        raise WoodgenError(f"{path}: no such file")
    if not path.is_file():
        raise WoodgenError(f"{path}: not a file")
    if not os.access(path, os.R_OK):
        raise WoodgenError(f"{path}: not readable")
    kind = READABLE[ext].key
    info = {"path": str(path.resolve()), "kind": kind}
    info.update(ASSET_INFO[kind](path))
    return info


def _usd_info(path: Path) -> dict:
    from pxr import Tf, Usd, UsdGeom

    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as exc:
        quoted = re.findall(r"'([^']+)'", str(exc))  # pxr: "Error in '...' at line ... : 'why'"
        raise WoodgenError(f"{path}: cannot read it as USD ({quoted[-1] if quoted else 'error'})") from None
    if stage is None:
        raise WoodgenError(f"{path}: cannot read it as USD")
    prims = list(stage.Traverse())
    if not any(p.IsA(UsdGeom.Mesh) for p in prims):
        raise WoodgenError(f"{path}: no mesh in it")
    ages = []
    for prim in prims:
        attr = prim.GetAttribute("woodgen:ageYears")
        if attr and attr.HasValue():
            times = attr.GetTimeSamples()
            ages = ([[float(t), float(attr.Get(t))] for t in times] if times
                    else [[stage.GetStartTimeCode(), float(attr.Get())]])
            break
    return {"usd_ages": ages}


def _gltf_info(path: Path) -> dict:
    try:
        import pygltflib
    except ImportError:
        raise WoodgenError("rendering a glTF file needs pygltflib: pip install 'woodgen[render]'") from None
    try:
        if path.suffix.lower() == ".glb":
            with open(path, "rb") as fh:
                if fh.read(4) != b"glTF":
                    raise ValueError("no glTF header")
        gltf = pygltflib.GLTF2().load(str(path))
        if gltf is None or not gltf.meshes:
            raise ValueError("no mesh in it")
    except Exception as exc:  # noqa: BLE001 - any failure to parse the file is a bad input
        raise WoodgenError(f"{path}: cannot read it as glTF ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    extras = (gltf.asset.extras or {}) if gltf.asset else {}
    ages = extras.get("ages") if isinstance(extras, dict) else None
    return {"gltf_ages": [float(a) for a in ages] if isinstance(ages, list) else [],
            "seconds_per_section": float(extras.get("seconds_per_section") or 1.0)
            if isinstance(extras, dict) else 1.0}


#: What the captions need of an asset, by format (:attr:`woodgen.export.format.Format.key`,
#: also the asset's ``kind`` in the job, which picks the Blender importer).
ASSET_INFO = {"usd": _usd_info, "gltf": _gltf_info}


def _tokens(value):
    if isinstance(value, str):
        value = value.split(",")
    return [str(v).strip().lower() for v in value if str(v).strip()]


def _frames(value):
    toks = _tokens(value)
    if not toks:
        raise WoodgenError("--frames: give first, mid, last and/or frame numbers")
    out = []
    for t in toks:
        if t not in FRAMES and not (t.isdigit() or (t.startswith("-") and t[1:].isdigit())):
            raise WoodgenError(f"--frames {t!r}: want first, mid, last or a frame number")
        tok = t if t in FRAMES else int(t)
        if tok not in out:
            out.append(tok)
    return out


def _views(value):
    toks = _tokens(value)
    bad = [t for t in toks if t not in VIEWS]
    if bad or not toks:
        raise WoodgenError(f"--views {','.join(bad) or '(none)'}: choose from {','.join(VIEWS)}")
    return list(dict.fromkeys(toks))


def _res(value):
    try:
        w, h = (int(v) for v in (value.lower().split("x") if isinstance(value, str) else value))
    except (ValueError, TypeError, AttributeError):
        raise WoodgenError(f"--res {value!r}: want WxH, e.g. 320x240") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise WoodgenError(f"--res {w}x{h}: each side must be in [16, 4096] pixels")
    return w, h


def _int_in(name, value, lo, hi):
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise WoodgenError(f"--{name} {value!r}: want an integer") from None
    if not lo <= v <= hi:
        raise WoodgenError(f"--{name} must be in [{lo}, {hi}], got {v}")
    return v


# --- the Blender process ----------------------------------------------------------


def _run(exe, script, job, report, kept):
    env = dict(os.environ)
    if Path(exe).resolve() != Path(sys.executable).resolve():
        for var in ("PYTHONPATH", "PYTHONHOME"):  # woodgen's numpy must not leak into bpy's
            env.pop(var, None)
    try:
        proc = subprocess.Popen([exe, str(script), str(job)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env)
    except OSError as exc:
        raise WoodgenError(f"cannot run {exe}: {exc.strerror}; to make a bpy Python: "
                           f"{INSTALL_HINT}") from None
    for line in proc.stdout:
        report(line.rstrip("\n"))
    err = proc.stderr.read()
    rc = proc.wait()
    if rc == 0:
        return
    lines = [ln.strip() for ln in err.splitlines() if ln.strip()]
    msg = next((ln.removeprefix("error: ") for ln in reversed(lines) if ln.startswith("error: ")),
               lines[-1] if lines else f"exit status {rc}")
    where = f" (kept {kept})" if kept else ""
    if rc == 2:
        if "cannot import" in msg:
            msg += f"; to make a bpy Python: {INSTALL_HINT}"
        raise WoodgenError(f"render: {msg}{where}")
    raise RuntimeError(f"renderer {exe} failed: {msg}{where}")
