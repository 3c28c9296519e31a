"""Validation of written assets: ``woodgen validate FILE``.

USD (``.usda``/``.usdc``/``.usd``/``.usdz``): every validator registered with
``pxr.UsdValidation`` (all plugins' validators, over every time code), and,
when asked (:func:`check_file` ``omniverse=True``; the CLI asks whenever the
``omniverse-asset-validator`` package is installed), NVIDIA's Omniverse Asset
Validator with its default rules over every variant. Nothing either reports is
dropped or rewritten: their errors (pxr ``Error``, Omniverse ``ERROR`` and
``FAILURE``) are problems, their warnings (pxr ``Warn``, Omniverse
``WARNING``) are warnings, each line naming the validator and its rule.
woodgen adds its own geometry checks on every ``UsdGeom.Mesh`` at every
authored time sample and at the default time when any of its attributes has a
default value (so a default-time value with no default points is caught), for
the default variant selection and for each variant of every variant set:

- ``faceVertexCounts`` sums to ``len(faceVertexIndices)``, every face has >= 3
  vertices, every index is in ``[0, len(points))``;
- normals and every primvar have the element count their interpolation needs
  (constant 1, uniform = faces, vertex/varying = points, faceVarying = indices),
  using the primvar's indices when it is indexed;
- the authored extent is the points' bounds: it contains them and is no looser
  (float tolerance), as ``UsdGeom.Boundable.ComputeExtent`` gives;
- half-way between two samples whose points USD blends (same count), the
  blended extent contains the blended points; where the counts differ USD
  holds the earlier points while it blends the extent, which no authored
  extent can follow exactly, so that interval is not checked;
- no NaN or infinity in points, normals, extent or floating-point primvars.

glTF (``.glb``/``.gltf``): :func:`woodgen.tools.gltf_validator.validate_gltf_file`
(the Khronos glTF-Validator through Node). A file that could not be validated
(module or Node missing) is reported as a problem: "not validated" is not "valid".
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import WoodgenError
from ..export import READABLE

#: UsdValidation error types that are problems, and those that are warnings
#: (Info is neither).
_PROBLEM_TYPES = ("Error",)
_WARNING_TYPES = ("Warn",)
#: Omniverse Asset Validator severities that are problems, and warnings.
_OMNI_PROBLEMS = ("ERROR", "FAILURE")
_OMNI_WARNINGS = ("WARNING",)
#: Relative slack of the extent check: float32 points are rounded at ~6e-8.
_EXTENT_RTOL = 1e-5


class Report(NamedTuple):
    """What the validators say of one file: ``problems`` (errors: the file is
    not valid) and ``warnings`` (each validator's advice), readable lines."""

    problems: list
    warnings: list


def omniverse_available() -> bool:
    """Whether NVIDIA's Omniverse Asset Validator (``omniverse-asset-validator``) is installed."""
    import importlib.util

    try:
        return importlib.util.find_spec("omni.asset_validator") is not None
    except ModuleNotFoundError:
        return False


def validate_file(path, omniverse: bool = False) -> list[str]:
    """Problems found in one asset file; an empty list means valid (the
    warnings are in :func:`check_file`).

    Parameters
    ----------
    path : str or Path
        A USD or glTF file woodgen can read.
    omniverse : bool
        USD: also run the Omniverse Asset Validator (a problem when it is not installed).

    Raises
    ------
    WoodgenError
        The file does not exist, is not readable, is not a USD/glTF file, or
        pxr cannot open it at all.
    """
    return check_file(path, omniverse).problems


def check_file(path, omniverse: bool = False) -> Report:
    """The problems and warnings of one asset file (see :func:`validate_file`)."""
    p = Path(path)
    if not p.exists():
        raise WoodgenError(f"no such file: {p}")
    if not p.is_file():
        raise WoodgenError(f"not a file: {p}")
    try:
        with open(p, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise WoodgenError(f"cannot read {p}: {exc.strerror}") from None
    ext = p.suffix.lower()
    if ext not in READABLE:
        raise WoodgenError(f"cannot validate '{ext or p.name}' files "
                           f"(known: {', '.join(READABLE)})")
    if READABLE[ext].key == "usd":
        return usd_report(p, omniverse)
    return Report(READABLE[ext].validate(p), [])


def validate_gltf(p: Path) -> list[str]:
    """Problems of a glTF file (see the module docstring)."""
    try:
        from . import gltf_validator
    except ModuleNotFoundError as exc:
        if exc.name == "woodgen.tools.gltf_validator":
            return ["not validated: the glTF validator module (woodgen.tools.gltf_validator) "
                    "is not installed in this woodgen"]
        raise
    available, problems = gltf_validator.validate_gltf_file(p)
    if not available:
        why = "; ".join(problems) or ("the Khronos glTF-Validator is not available "
                                      "(needs Node.js and the npm package gltf-validator)")
        return [f"not validated: {why}"]
    return list(problems)


# USD -----------------------------------------------------------------------


def validate_usd(p: Path) -> list[str]:
    """Problems of a USD file (see the module docstring)."""
    return usd_report(p).problems


def usd_report(p: Path, omniverse: bool = False) -> Report:
    """Problems and warnings of a USD file (see the module docstring)."""
    from .. import schema as _schema
    from pxr import Sdf, Tf, Usd

    _schema.register()
    try:
        cached = Sdf.Layer.Find(str(p))
        if cached:
            # open elsewhere in this process: read what is on disk now
            cached.Reload()
        layer = Sdf.Layer.FindOrOpen(str(p))
    except Tf.ErrorException as exc:
        raise WoodgenError(f"cannot open {p} as USD: {_first_line(exc)}") from None
    if layer is None:
        raise WoodgenError(f"cannot open {p} as USD")
    try:
        stage = Usd.Stage.Open(layer, Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise WoodgenError(f"cannot open {p} as USD: {_first_line(exc)}") from None
    errors, warnings = _usd_validation(stage)
    base = errors + _mesh_checks(stage)
    problems = _publish_checks(p) + _texture_digest_checks(p, stage) + list(base)
    seen = set(base) | set(warnings)
    # Each variant of every variant set, one at a time (selections in the session
    # layer, so the file is untouched); only problems the default selection does
    # not already show are added, labelled with the variant.
    # (The list is collected first: switching variants recomposes the stage.)
    sets = [(prim.GetPath(), name, prim.GetVariantSets().GetVariantSet(name).GetVariantSelection(),
             list(prim.GetVariantSets().GetVariantSet(name).GetVariantNames()))
            for prim in stage.Traverse() for name in prim.GetVariantSets().GetNames()]
    for prim_path, set_name, original, variants in sets:
        for variant in variants:
            if variant == original:
                continue
            vset = stage.GetPrimAtPath(prim_path).GetVariantSets().GetVariantSet(set_name)
            with Usd.EditContext(stage, stage.GetSessionLayer()):
                vset.SetVariantSelection(variant)
            v_errors, v_warnings = _usd_validation(stage)
            for out, msgs in ((problems, v_errors + _mesh_checks(stage)), (warnings, v_warnings)):
                for msg in msgs:
                    if msg not in seen:
                        seen.add(msg)
                        out.append(f"[variant {prim_path}{{{set_name}={variant}}}] {msg}")
            with Usd.EditContext(stage, stage.GetSessionLayer()):
                vset.ClearVariantSelection()
    if omniverse:
        o_problems, o_warnings = _omniverse(p)
        problems += o_problems
        warnings += o_warnings
    return Report(problems, warnings)


def _omniverse(p: Path) -> tuple[list, list]:
    """(problems, warnings) of NVIDIA's Omniverse Asset Validator (its default
    rules, every variant), one line per distinct issue; a problem when the
    package is not installed ("not validated" is not "valid")."""
    if not omniverse_available():
        return (["not validated by the Omniverse Asset Validator: the package "
                 "omniverse-asset-validator is not installed (pip install omniverse-asset-validator)"], [])
    import logging

    logger = logging.getLogger("omni.asset_validator")
    level = logger.level
    logger.setLevel(logging.ERROR)  # its INFO lines (plugins, progress) are not findings
    try:
        import omni.asset_validator as oav

        results = oav.ValidationEngine(variants=True).validate(str(p))
    finally:
        logger.setLevel(level)
    problems, warnings, seen = [], [], set()
    for issue in results.issues():
        severity = issue.severity.name if issue.severity is not None else "ERROR"
        rule = issue.rule.__name__ if issue.rule is not None else "-"
        at = _omni_site(issue.at)
        msg = f"Omniverse {severity} {rule}: {' '.join(str(issue.message).split())}" + (f" (at {at})" if at else "")
        if msg in seen:
            continue
        seen.add(msg)
        (warnings if severity in _OMNI_WARNINGS else problems if severity in _OMNI_PROBLEMS else []).append(msg)
    return sorted(problems), sorted(warnings)


def _omni_site(at) -> str:
    """The prim or attribute path (or layer) an Omniverse issue is at."""
    if at is None:
        return ""
    value = getattr(at, "path", None)
    if value is not None:
        return str(value)
    layer = getattr(at, "root_layer", None) or at
    value = getattr(layer, "identifier", None) if not hasattr(at, "prim_id") else None
    if value is not None:
        return str(value)
    prim = getattr(at, "prim_id", None)
    name = getattr(at, "name", None)
    if prim is not None and name is not None:
        return f"{getattr(prim, 'path', prim)}.{name}"
    return str(at)


def _publish_checks(p: Path) -> list[str]:
    """An unfinished switch of the file's asset (a generate killed while
    publishing): the folder may hold old and new files side by side until the
    next run writing the asset restores it."""
    from ..publish import pending

    left = pending(p.parent, [p.stem])
    return [f"{p}: an interrupted woodgen generate left this asset half replaced "
            f"(journal {left[0].name}); the next generate writing it restores it"] if left else []


def _texture_digest_checks(p: Path, stage) -> list[str]:
    """The textures next to the layer (inside the package for ``.usdz``) are the
    ones it was written with: the digest of their paths and bytes
    (:func:`woodgen.export.texturing.texture_digest`) is the one in the root
    prim's assetInfo ``woodgen:textures``. A layer without it is not checked."""
    from ..export.texturing import texture_digest
    from ..export.usd import TEXTURES_INFO

    root = stage.GetDefaultPrim()
    info = root.GetAssetInfoByKey(TEXTURES_INFO) if root else None
    if not info or "folder" not in info or "sha256" not in info:
        return []
    folder = str(info["folder"])
    if p.suffix.lower() == ".usdz":
        import zipfile

        with zipfile.ZipFile(p) as zf:
            files = {n: zf.read(n) for n in zf.namelist() if n.startswith(folder + "/")}
    else:
        base = p.parent / folder
        files = {f.relative_to(p.parent).as_posix(): f.read_bytes()
                 for f in sorted(base.rglob("*")) if f.is_file()} if base.is_dir() else {}
    if texture_digest(files) == str(info["sha256"]):
        return []
    return [f"{p}: the textures in {folder}/ ({len(files)} files) are not the ones this file was "
            f"written with ({int(info.get('files', 0))} files, sha256 {str(info['sha256'])[:12]}...): "
            f"they were changed or belong to another run"]


def _first_line(exc) -> str:
    """The message of a pxr error without its C++ source location."""
    text = " ".join(str(exc).split())
    m = re.search(r" : '(.*)'\s*$", text)
    return m.group(1) if m else (text or type(exc).__name__)


def _usd_validation(stage) -> tuple[list, list]:
    """(errors, warnings) of every registered UsdValidation validator over the
    stage and all time codes."""
    from pxr import Gf, UsdValidation

    registry = UsdValidation.ValidationRegistry()
    validators = registry.GetOrLoadAllValidators()
    ctx = UsdValidation.ValidationContext(validators)
    time_range = UsdValidation.ValidationTimeRange(Gf.Interval.GetFullInterval(), True)
    errors = ctx.Validate(stage, time_range)
    problems, warnings = [], []
    for err in errors:
        if err.HasNoError():
            continue
        kind = str(err.GetType()).rsplit(".", 1)[-1]
        if kind not in _PROBLEM_TYPES + _WARNING_TYPES:
            continue
        name = err.GetIdentifier() if hasattr(err, "GetIdentifier") else err.GetName()
        sites = ", ".join(str(s.GetPrim().GetPath()) if s.GetPrim() else
                          str(s.GetLayer().identifier if s.GetLayer() else "")
                          for s in err.GetSites())
        msg = " ".join(err.GetMessage().split())
        line = f"UsdValidation {kind} {name}: {msg}" + (f" (at {sites})" if sites else "")
        (problems if kind in _PROBLEM_TYPES else warnings).append(line)
    return sorted(problems), sorted(warnings)


def _mesh_checks(stage) -> list[str]:
    from pxr import Usd, UsdGeom

    out = []
    if not stage.GetDefaultPrim():
        out.append("stage: no valid defaultPrim")
    for prim in Usd.PrimRange(stage.GetPseudoRoot(), Usd.TraverseInstanceProxies()):
        if prim.IsA(UsdGeom.Mesh):
            out += check_mesh(UsdGeom.Mesh(prim))
    return out


def _times(attrs) -> list:
    """The default time (when anything has a default value, or nothing is
    time-sampled) and every authored time sample."""
    from pxr import Usd

    authored = [a for a in attrs if a and a.HasAuthoredValue()]
    ts = sorted({t for a in authored for t in a.GetTimeSamples()})
    default = Usd.TimeCode.Default()
    has_default = any(a.Get(default) is not None for a in authored)
    return ([default] if has_default or not ts else []) + [Usd.TimeCode(t) for t in ts]


def _arr(attr, t, dtype=None):
    if not attr or not attr.HasAuthoredValue() and not attr.HasValue():
        return None
    v = attr.Get(t)
    if v is None:
        return None
    return np.asarray(v, dtype=dtype)


def _tname(t) -> str:
    return "default" if t.IsDefault() else f"t={t.GetValue():g}"


def check_mesh(mesh) -> list[str]:
    """woodgen's own checks of one UsdGeom.Mesh at every authored time sample.

    Returns readable problem strings naming the prim and the time code.
    """
    from pxr import UsdGeom

    path = mesh.GetPath()
    pv_api = UsdGeom.PrimvarsAPI(mesh)
    primvars = [pv for pv in pv_api.GetPrimvars() if pv.HasAuthoredValue() or pv.IsIndexed()]
    attrs = [mesh.GetPointsAttr(), mesh.GetFaceVertexCountsAttr(), mesh.GetFaceVertexIndicesAttr(),
             mesh.GetNormalsAttr(), mesh.GetExtentAttr()] + [pv.GetAttr() for pv in primvars] + \
        [pv.GetIndicesAttr() for pv in primvars if pv.IsIndexed()]
    out = []
    times = _times(attrs)
    out += _check_between_samples(mesh, [t for t in times if not t.IsDefault()])
    for t in times:
        at = f"{path} at {_tname(t)}"
        pts = _arr(mesh.GetPointsAttr(), t, np.float64)
        counts = _arr(mesh.GetFaceVertexCountsAttr(), t, np.int64)
        idx = _arr(mesh.GetFaceVertexIndicesAttr(), t, np.int64)
        if pts is None or counts is None or idx is None:
            out.append(f"{at}: points, faceVertexCounts or faceVertexIndices missing")
            continue
        pts = pts.reshape(-1, 3)
        n_pts, n_faces, n_idx = len(pts), len(counts), len(idx)
        if not np.isfinite(pts).all():
            out.append(f"{at}: {int((~np.isfinite(pts)).any(axis=1).sum())} points are NaN or infinite")
        if int(counts.sum()) != n_idx:
            out.append(f"{at}: faceVertexCounts sum to {int(counts.sum())} "
                       f"but faceVertexIndices has {n_idx} entries")
        if n_faces and counts.min() < 3:
            out.append(f"{at}: {int((counts < 3).sum())} faces have fewer than 3 vertices")
        bad = (idx < 0) | (idx >= n_pts)
        if bad.any():
            first = int(np.nonzero(bad)[0][0])
            out.append(f"{at}: {int(bad.sum())} faceVertexIndices out of range [0, {n_pts}) "
                       f"(first: entry {first} = {int(idx[first])})")
        expected = {"constant": 1, "uniform": n_faces, "vertex": n_pts, "varying": n_pts,
                    "faceVarying": n_idx}
        nrm_attr = mesh.GetNormalsAttr()
        nrm = _arr(nrm_attr, t, np.float64)
        if nrm is not None and len(nrm):
            interp = mesh.GetNormalsInterpolation()
            want = expected.get(interp)
            if want is not None and len(nrm) != want:
                out.append(f"{at}: normals ({interp}) has {len(nrm)} elements, expected {want}")
            if not np.isfinite(nrm).all():
                out.append(f"{at}: normals contain NaN or infinity")
        ext = _arr(mesh.GetExtentAttr(), t, np.float64)
        if ext is not None:
            out += _check_extent(at, ext, pts)
        for pv in primvars:
            out += _check_primvar(at, pv, t, expected)
    return out


def _check_between_samples(mesh, times) -> list[str]:
    """Extent contains the points half-way between consecutive samples too,
    where USD blends the points (same count at both samples).

    Renderers evaluate fractional times (motion blur), where USD interpolates
    the extent and blends points of one count; points whose count changes are
    held, and no two-point extent sampled at the samples can follow a held
    shape while it blends, so those intervals are skipped.
    """
    from pxr import Usd

    out = []
    for a, b in zip(times, times[1:]):
        pa = _arr(mesh.GetPointsAttr(), a, np.float64)
        pb = _arr(mesh.GetPointsAttr(), b, np.float64)
        if pa is None or pb is None or pa.shape != pb.shape:
            continue
        t = Usd.TimeCode((a.GetValue() + b.GetValue()) / 2)
        pts = _arr(mesh.GetPointsAttr(), t, np.float64)
        ext = _arr(mesh.GetExtentAttr(), t, np.float64)
        if pts is None or ext is None:
            continue
        out += _check_extent(f"{mesh.GetPath()} at {_tname(t)} (between samples)", ext,
                             pts.reshape(-1, 3), tight=False)
    return out


def _check_extent(at: str, ext: np.ndarray, pts: np.ndarray, tight: bool = True) -> list[str]:
    """The extent contains the points and, when ``tight``, is their bounds."""
    if ext.shape != (2, 3):
        return [f"{at}: extent has shape {ext.shape}, expected (2, 3)"]
    if not np.isfinite(ext).all():
        return [f"{at}: extent contains NaN or infinity"]
    if not len(pts) or not np.isfinite(pts).all():
        return []
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    tol = _EXTENT_RTOL * max(float(np.abs(pts).max()), 1e-30)
    if (lo < ext[0] - tol).any() or (hi > ext[1] + tol).any():
        return [f"{at}: extent {ext.tolist()} does not contain the points "
                f"(bounds {[lo.tolist(), hi.tolist()]})"]
    if tight and ((ext[0] < lo - tol).any() or (ext[1] > hi + tol).any()):
        loose = float(max((lo - ext[0]).max(), (ext[1] - hi).max()))
        return [f"{at}: extent {ext.tolist()} is looser than the points' bounds "
                f"{[lo.tolist(), hi.tolist()]} by {loose:.3g}"]
    return []


def _check_primvar(at: str, pv, t, expected: dict) -> list[str]:
    name = pv.GetPrimvarName()
    interp = pv.GetInterpolation()
    value = pv.Get(t)
    if value is None:
        return []
    values = np.asarray(value)
    if pv.IsIndexed():
        ind = np.asarray(pv.GetIndices(t), dtype=np.int64)
        if len(ind) and ((ind < 0) | (ind >= len(values))).any():
            return [f"{at}: primvar {name} has indices out of range [0, {len(values)})"]
        n = len(ind)
    else:
        n = len(values) if values.ndim else 1
    out = []
    want = expected.get(interp)
    if want is not None:
        want *= max(pv.GetElementSize(), 1)
        if n != want:
            out.append(f"{at}: primvar {name} ({interp}) has {n} elements, expected {want}")
    if values.dtype.kind == "f" and not np.isfinite(values).all():
        out.append(f"{at}: primvar {name} contains NaN or infinity")
    return out
