"""Mesh builder speed (targets, on a 2-core machine):

1. a Section with 100 cracks on a 1 m log at the default resolution meshes in < 1 s;
2. all Sections of a 200,000-node x 120-Section simulation mesh in < 60 s.

Target 1 uses a synthetic 100-crack state (``tests/synthetic_simulation.py``: the
real 50,000-node lattice, hand-made radial checks). Target 2 runs on a synthetic
200,000-node x 120-Section result by default (``--source synthetic``, 100 cracks
opening over time), or on the real simulation (``--source simulate``; slow: it
runs woodgen.simulate first and reports that time separately), or on a pickled
SimulationResult (``--result FILE``). Both topology modes are timed.

    python benchmarks/bench_mesh.py [--source synthetic|simulate] [--nodes 200000]
                                    [--sections 120] [--cracks 100] [--skip-all]
                                    [--result FILE.pkl | --save-result FILE.pkl]
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from synthetic_simulation import synthetic_result  # noqa: E402
from woodgen import Spec  # noqa: E402
from woodgen.mesh import build_meshes, build_section_mesh  # noqa: E402


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def bench_one_section(cracks: int, repeats: int) -> dict:
    spec = Spec()  # defaults: 0.3 m x 1 m, 50,000 nodes, 256 segments, crack detail 64
    res = synthetic_result(spec.replace(sections=2), n_cracks=cracks, max_width=2e-3)
    k = len(res.states) - 1
    build_section_mesh(res, k, spec)  # warm-up: numba compile, KD-tree build
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        m = build_section_mesh(res, k, spec)
        times.append(time.perf_counter() - t)
    return {"bench": "one_section", "cracks_cut": len(m.meta["cracks"]), "nodes": res.lattice.n_nodes,
            "triangles": m.n_triangles, "vertices": len(m.vertices),
            "seconds_min": round(min(times), 3), "seconds_median": round(statistics.median(times), 3),
            "target_s": 1.0, "load": _load()}


def bench_all_sections(args) -> list[dict]:
    spec = Spec(nodes=args.nodes, sections=args.sections, seed=1)
    t = time.perf_counter()
    if args.result:
        with open(args.result, "rb") as fh:
            res = pickle.load(fh)
        spec = res.spec
        source = f"pickle:{os.path.basename(args.result)}"
    elif args.source == "simulate":
        from woodgen.simulation.run import simulate

        res = simulate(spec)
        source = "simulate"
        if args.save_result:  # so the meshing can be re-run without re-simulating
            with open(args.save_result, "wb") as fh:
                pickle.dump(res, fh, protocol=pickle.HIGHEST_PROTOCOL)
    else:
        res = synthetic_result(spec, n_cracks=args.cracks, max_width=3e-3)
        source = "synthetic"
    t_input = time.perf_counter() - t
    out = []
    for topo in ("varying", "stable"):
        t = time.perf_counter()
        seq = build_meshes(res, spec, topo)
        dt = time.perf_counter() - t
        tris = [m.n_triangles for m in seq.meshes]
        out.append({"bench": "all_sections", "source": source, "topology": topo,
                    "nodes": res.lattice.n_nodes, "sections": len(res.states),
                    "cracks_last": len(res.states[-1].cracks),
                    "cracks_cut_last": len(seq.meshes[-1].meta["cracks"]),
                    "triangles_min": min(tris), "triangles_max": max(tris),
                    "seconds": round(dt, 2), "seconds_per_section": round(dt / len(seq.meshes), 4),
                    "input_seconds": round(t_input, 2), "target_s": 60.0,
                    "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                    "load": _load()})
        del seq
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--source", choices=("synthetic", "simulate"), default="synthetic")
    ap.add_argument("--result", help="pickled SimulationResult to mesh instead")
    ap.add_argument("--save-result", help="with --source simulate: pickle the result here")
    ap.add_argument("--nodes", type=int, default=200_000)
    ap.add_argument("--sections", type=int, default=120)
    ap.add_argument("--cracks", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--skip-all", action="store_true", help="only the one-Section benchmark")
    args = ap.parse_args()
    row = bench_one_section(args.cracks, args.repeats)
    print(json.dumps(row), flush=True)
    rows = [row]
    if not args.skip_all:
        for r in bench_all_sections(args):
            print(json.dumps(r), flush=True)
            rows.append(r)
    print("\nsummary:")
    for r in rows:
        if r["bench"] == "one_section":
            print(f"  1 Section, {r['cracks_cut']} cracks, {r['triangles']} triangles: "
                  f"{r['seconds_median']} s median, {r['seconds_min']} s min (target < 1 s; load {r['load']})")
        else:
            print(f"  {r['sections']} Sections x {r['nodes']} nodes ({r['source']}, {r['topology']}): "
                  f"{r['seconds']} s (target < 60 s), {r['triangles_min']}-{r['triangles_max']} triangles, "
                  f"peak {r['peak_rss_mb']} MB (load {r['load']})")


if __name__ == "__main__":
    main()
