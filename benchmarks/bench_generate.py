"""``woodgen generate`` time by stage (targets on a 2-core machine, issue 27):

1. the default ``woodgen generate -o a.usd -o a.glb`` in at most 15 s wall once the
   kernels are compiled (warm);
2. the mesh stage no slower than the simulation stage (mesh / simulate <= 1) for
   every preset in ``samples/`` and for the white oak case
   (``--species white_oak --diameter 0.45 --length 1.5 --years 8 --seed 21``);
3. the texture bake (the appearance stage) under 5 s.

Every run is a fresh ``woodgen generate --json`` process in a temporary folder;
the stage times are the pipeline's own (``timings`` of its summary), the wall time
is measured around the process (start-up and imports included).

* **cold**: one run with an empty numba cache (``NUMBA_CACHE_DIR`` set to a new
  temporary folder), so every kernel compiles: what a first run costs;
* **warm**: ``--repeat`` runs with the usual cache, each stage's median printed;
* **ratios**: one run of each preset (``samples/*.toml`` but the farm file) and of
  the white oak case, the mesh / simulate ratio printed. The textures are baked at
  ``--preset-texture-size`` (default 256: the ratio does not depend on it, the run
  time does).

The machine's load average is printed with each run: timings of the same code
vary with it, the ratios and the counts much less. Nothing is asserted: this
measures.

    python benchmarks/bench_generate.py [--repeat 3] [--skip-cold] [--skip-ratios]
        [--presets hinoki_5y,white_oak] [--preset-texture-size 256] [--fast]
        [--flags '--topology stable'] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STAGES = ("lattice", "simulate", "cracks", "mesh", "appearance", "export")
#: the default run's outputs (the quick start's USD and GLB)
DEFAULT_OUTPUTS = ("-o", "a.usd", "-o", "a.glb")
#: issue 27's white oak case
WHITE_OAK = ["--species", "white_oak", "--diameter", "0.45", "--length", "1.5", "--years", "8",
             "--seed", "21"]


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def generate(args: list[str], env: dict | None = None) -> dict:
    """One ``woodgen generate --json`` in a temporary folder: its summary plus
    ``wall`` (s, around the process) and the load averages before and after."""
    with tempfile.TemporaryDirectory(prefix="woodgen-bench-") as tmp:
        load0 = _load()
        t = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "woodgen_cli", "generate", "--json", *args],
                              cwd=tmp, env={**os.environ, **(env or {})}, capture_output=True, text=True)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            raise SystemExit(f"woodgen generate {' '.join(args)} failed:\n{proc.stderr.strip()[-2000:]}")
        out = json.loads(proc.stdout)
        out["wall"] = wall
        out["load"] = (load0, _load())
        return out


def _stages(t: dict) -> str:
    return ", ".join(f"{k} {t.get(k, 0.0):.1f}" for k in STAGES)


def cold(extra: list[str]) -> dict:
    with tempfile.TemporaryDirectory(prefix="woodgen-bench-numba-") as cache:
        run = generate([*extra, *DEFAULT_OUTPUTS], env={"NUMBA_CACHE_DIR": cache})
    print(f"cold (empty numba cache): {run['wall']:.1f} s wall; stages {_stages(run['timings'])} "
          f"[load {run['load'][0]} -> {run['load'][1]}]", flush=True)
    return run


def warm(extra: list[str], repeat: int) -> dict:
    generate([*extra, "--nodes", "2000", "--sections", "2", "--texture-size", "64", *DEFAULT_OUTPUTS])  # fills the cache
    runs = []
    for k in range(repeat):
        run = generate([*extra, *DEFAULT_OUTPUTS])
        runs.append(run)
        print(f"warm run {k + 1}: {run['wall']:.1f} s wall; stages {_stages(run['timings'])} "
              f"[load {run['load'][0]} -> {run['load'][1]}]", flush=True)
    med = {s: statistics.median(r["timings"].get(s, 0.0) for r in runs) for s in STAGES}
    wall = statistics.median(r["wall"] for r in runs)
    print(f"warm median of {repeat}: {wall:.1f} s wall (target 15 s), stages sum "
          f"{sum(med.values()):.1f} s; {_stages(med)}; appearance {med['appearance']:.1f} s (target 5 s)",
          flush=True)
    return {"wall": wall, "stages": med, "runs": runs}


def cases(selected: str | None) -> list[tuple[str, list[str]]]:
    presets = sorted(p for p in (ROOT / "samples").glob("*.toml") if p.stem != "farm")
    out = [(p.stem, [str(p)]) for p in presets] + [("white_oak", WHITE_OAK)]
    if selected:
        want = set(selected.split(","))
        unknown = want - {name for name, _ in out}
        if unknown:
            raise SystemExit(f"unknown case(s): {', '.join(sorted(unknown))}; "
                             f"known: {', '.join(name for name, _ in out)}")
        out = [c for c in out if c[0] in want]
    return out


def ratios(selected: str | None, texture_size: int, extra: list[str]) -> list[dict]:
    rows = []
    for name, args in cases(selected):
        run = generate([*args, *extra, "--texture-size", str(texture_size), *DEFAULT_OUTPUTS])
        t = run["timings"]
        ratio = t["mesh"] / max(t["simulate"], 1e-9)
        rows.append({"case": name, "mesh": t["mesh"], "simulate": t["simulate"], "ratio": ratio,
                     "nodes": run["nodes"], "timings": t, "load": run["load"]})
        print(f"{name:22s} mesh {t['mesh']:7.1f} s  simulate {t['simulate']:7.1f} s  mesh/simulate "
              f"{ratio:5.2f}{'  (over 1)' if ratio > 1 else ''}  [{run['nodes']} nodes; load "
              f"{run['load'][0]} -> {run['load'][1]}]", flush=True)
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="warm runs of the default (median printed)")
    ap.add_argument("--skip-cold", action="store_true")
    ap.add_argument("--skip-warm", action="store_true")
    ap.add_argument("--skip-ratios", action="store_true")
    ap.add_argument("--presets", default=None,
                    help="comma-separated cases for the ratios (preset stems, white_oak); default all")
    ap.add_argument("--preset-texture-size", type=int, default=256)
    ap.add_argument("--fast", action="store_true", help="time `generate --fast` instead of the default")
    ap.add_argument("--flags", default="", help="more generate flags for every run, e.g. '--topology stable'")
    ap.add_argument("--json", action="store_true", help="also print everything as one JSON object")
    a = ap.parse_args(argv)
    import shlex

    extra = (["--fast"] if a.fast else []) + shlex.split(a.flags)
    print(f"woodgen generate {' '.join(extra + list(DEFAULT_OUTPUTS))}; "
          f"{os.cpu_count()} CPUs; load {_load()}", flush=True)
    out = {}
    if not a.skip_cold:
        out["cold"] = cold(extra)
    if not a.skip_warm:
        out["warm"] = warm(extra, a.repeat)
    if not a.skip_ratios:
        out["ratios"] = ratios(a.presets, a.preset_texture_size, extra)
    if a.json:
        print(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
