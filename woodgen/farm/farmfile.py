"""Farm files: reading, validating and expanding a farm spec (TOML) into tasks.

A farm spec names a base preset and the variations::

    name = "{species}_d{diameter}_{years}y_s{seed}"   # folder/file name template
    formats = ["usdc", "glb"]      # one file per format in each asset folder
    count = 2                      # random seeds per combination
    seed = 7                       # farm seed the per-asset seeds derive from
    preset = "hinoki_5y.toml"      # optional, relative to the farm file
    asset_timeout = 600            # optional: seconds an asset may go without progress
    [base]                         # values over the preset
    nodes = 5000
    [vary]                         # lists, or ranges {start, stop, step} / {start, stop, num}
    species = ["hinoki", "sugi"]
    diameter = [0.2, 0.3]
    years = { start = 1, stop = 5, step = 2 }

The number of assets is counted before anything is expanded; each task is a
plain dict (name, spec, formats) that runs the same on any worker.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from pathlib import Path

from ..errors import SpecError
from ..export import EXTENSIONS
from ..spec import Spec, load_preset, read_toml

#: A farm's formats: the extensions woodgen writes, without the dot.
FORMATS = tuple(ext.lstrip(".") for ext in EXTENSIONS)
VARIABLE = ("species", "diameter", "length", "years", "climate", "sections", "nodes", "schedule",
            "emc", "ring_boundary_strength")
_NAME_OK = re.compile(r"[^A-Za-z0-9_.-]+")


#: Most assets one farm may make unless the caller raises it (``--max-assets``):
#: the farm's size is counted before anything is expanded.
MAX_ASSETS = 10_000


def load_farm(path, max_assets: int = MAX_ASSETS) -> dict:
    """Read and validate a farm spec; returns ``{"tasks": [...], "formats": [...]}``,
    with ``"asset_timeout"`` (seconds) when the file sets one.

    Every combination's spec is validated here, before any work starts, so a bad
    value is one error line (with the farm file's name) and nothing is written.
    The number of assets is counted from the ``vary`` lists and ranges before any
    is expanded; more than ``max_assets`` is an error.
    """
    p = Path(path)
    if not isinstance(max_assets, int) or isinstance(max_assets, bool) or max_assets < 1:
        raise SpecError(f"max_assets must be a whole number >= 1, got {max_assets!r}")
    data = read_toml(p, "farm spec")
    _check_farm_keys(data, p)
    base = _farm_base(data, p)
    formats = _farm_formats(data, p)
    count, farm_seed = _farm_count_and_seed(data, p)
    template = str(data.get("name", "{species}_d{diameter}_{years}y_s{seed}"))
    axes = _farm_axes(data.get("vary", {}), count, max_assets, p)
    tasks, names = [], set()
    for combo in itertools.product(*[v for _, v in axes]):
        values = dict(zip([k for k, _ in axes], combo))
        combo_key = json.dumps(values, sort_keys=True)
        for k in range(count):
            task = _farm_task(base, values, _derive_seed(farm_seed, combo_key, k), k, template, formats, p)
            if task["name"] in names:
                raise SpecError(f"{p}: name template gives '{task['name']}' twice; add {{seed}} or {{index}}")
            names.add(task["name"])
            tasks.append(task)
    if not tasks:
        raise SpecError(f"{p}: the farm makes no assets")
    farm = {"tasks": tasks, "formats": list(formats)}
    if "asset_timeout" in data:
        farm["asset_timeout"] = _farm_timeout(data["asset_timeout"], p)
    return farm


def _farm_timeout(value, p: Path) -> float:
    """The farm's ``asset_timeout``: seconds an asset may go without progress."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not 0 < value < float("inf"):
        raise SpecError(f"{p}: asset_timeout must be a number of seconds > 0, got {value!r:.40}")
    return float(value)


def _check_farm_keys(data: dict, p: Path) -> None:
    known = {"name", "formats", "count", "seed", "preset", "base", "vary", "asset_timeout"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise SpecError(f"{p}: unknown farm key(s): {', '.join(unknown)}")
    for key, kind, what in (("base", dict, "a table"), ("vary", dict, "a table"),
                            ("preset", str, "a file name"), ("name", str, "a string")):
        if key in data and not isinstance(data[key], kind):
            raise SpecError(f"{p}: '{key}' must be {what}, got {data[key]!r:.60}")


def _farm_base(data: dict, p: Path) -> Spec:
    """The spec every task starts from: defaults, the preset, then ``[base]``."""
    base = Spec()
    if "preset" in data:
        base = load_preset(p.parent / str(data["preset"]))
    base_values = base.to_dict()
    base_values.update(data.get("base", {}))
    return Spec.from_mapping(base_values, origin=f"{p} [base]")


def _farm_formats(data: dict, p: Path) -> list:
    formats = data.get("formats", ["usdc"])
    if isinstance(formats, str):
        formats = [formats]
    if not isinstance(formats, list) or not formats:
        raise SpecError(f"{p}: formats must be a list of {', '.join(FORMATS)}")
    for f in formats:
        if f not in FORMATS:
            raise SpecError(f"{p}: unknown format {f!r:.40} (known: {', '.join(FORMATS)})")
    if len(set(formats)) != len(formats):
        raise SpecError(f"{p}: formats lists a format twice")
    return formats


def _farm_count_and_seed(data: dict, p: Path) -> tuple[int, int]:
    count = data.get("count", 1)
    if not isinstance(count, int) or isinstance(count, bool) or not 1 <= count <= 10_000:
        raise SpecError(f"{p}: count must be an integer in [1, 10000], got {count!r:.40}")
    farm_seed = data.get("seed", 0)
    if not isinstance(farm_seed, int) or isinstance(farm_seed, bool) or farm_seed < 0:
        raise SpecError(f"{p}: seed must be a non-negative integer, got {farm_seed!r:.40}")
    return count, farm_seed


def _farm_axes(vary: dict, count: int, max_assets: int, p: Path) -> list:
    """[(key, values)] of the varied parameters, counted against ``max_assets``
    before any range is expanded, each value checked on its own."""
    total = count
    for key, values in vary.items():
        if key not in VARIABLE:
            raise SpecError(f"{p}: cannot vary '{key}' (can vary: {', '.join(VARIABLE)})")
        total *= _count(values, key, p)
    if total > max_assets:
        raise SpecError(f"{p}: the farm makes {total:,} assets, more than the limit of "
                        f"{max_assets:,} (check the vary ranges, or raise the limit with "
                        f"--max-assets)")
    axes = []
    for key, values in vary.items():
        expanded = _expand(values, key, p)
        for v in expanded:  # a value bad on its own is an input error for the whole farm
            try:
                Spec().replace(**{key: v})
            except SpecError as exc:
                raise type(exc)(f"{p}: vary.{key} = {v!r}: {exc}") from None
        axes.append((key, expanded))
    return axes


def _farm_task(base: Spec, values: dict, seed: int, k: int, template: str, formats: list, p: Path) -> dict:
    """One task: its name (from the template), spec and formats."""
    try:
        spec = base.replace(**values, seed=seed)
        error = None
    except SpecError as exc:
        # Values fine one by one but not together (an age variant past this
        # combination's years, say): this asset fails, the others go on.
        spec, error = base.replace(seed=seed), str(exc)
    fields = spec.to_dict()
    fields.update(values)
    fields["index"] = k
    try:
        name = template.format(**fields)
    except (KeyError, IndexError, ValueError, AttributeError, TypeError) as exc:
        raise SpecError(f"{p}: bad name template {template!r:.60}: {exc}") from None
    name = _NAME_OK.sub("-", name).strip(".-") or "asset"
    task = {"name": name, "spec": spec.to_dict(), "formats": list(formats)}
    if error:
        task["error"] = error
    return task


def _range(values, key, origin) -> tuple[float, float, float | None, int]:
    """(start, stop, step or None, number of values) of a ``{start, stop, step}`` or
    ``{start, stop, num}`` range, without expanding it."""
    try:
        if set(values) - {"start", "stop", "step", "num"} or ("num" in values) == ("step" in values):
            raise ValueError
        for v in values.values():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TypeError
        start, stop = float(values["start"]), float(values["stop"])
        if not (math.isfinite(start) and math.isfinite(stop)):
            raise ValueError
        if "num" in values:
            if not isinstance(values["num"], int) or values["num"] < 1:
                raise ValueError
            return start, stop, None, values["num"]
        step = float(values["step"])
        if not (math.isfinite(step) and step > 0) or stop < start:
            raise ValueError
        n = (stop - start) / step + 1e-9
        if not math.isfinite(n):
            raise ValueError
        return start, stop, step, int(n) + 1
    except (KeyError, ValueError, TypeError, OverflowError):
        raise SpecError(f"{origin}: vary.{key} range needs numbers start <= stop and a positive "
                        f"step, or a whole num >= 1") from None


def _count(values, key, origin) -> int:
    """How many values a ``vary`` entry has, counted without expanding it."""
    if isinstance(values, list):
        if not values:
            raise SpecError(f"{origin}: vary.{key} is empty")
        return len(values)
    if isinstance(values, dict):
        return _range(values, key, origin)[3]
    return 1


def _expand(values, key, origin):
    if isinstance(values, list):
        if not values:
            raise SpecError(f"{origin}: vary.{key} is empty")
        return values
    if isinstance(values, dict):
        start, stop, step, n = _range(values, key, origin)
        if step is None:
            out = [start + (stop - start) * i / max(n - 1, 1) for i in range(n)]
        else:
            out = [start + i * step for i in range(n)]
        out = [round(v, 9) for v in out]
        return [int(v) if key in ("sections", "nodes") else v for v in out]
    return [values]


def _derive_seed(farm_seed: int, combo_key: str, k: int) -> int:
    """A per-asset seed that depends only on the farm seed, the combination and k,
    never on the order assets are listed or run in."""
    h = hashlib.sha256(f"{farm_seed}|{combo_key}|{k}".encode()).digest()
    return int.from_bytes(h[:4], "little")
