"""Lattice build time and peak memory, 2,000 to 1,000,000 nodes (target:
1,000,000 nodes in < 30 s and < 2 GB). Each size runs in a fresh process so the
peak resident memory is that build's own.

    python benchmarks/bench_lattice.py [--sizes 20000,200000,1000000]
"""

import argparse
import json
import subprocess
import sys

CHILD = r"""
import json, resource, sys, time
from woodgen import load_species
from woodgen.simulation.lattice import build_lattice
n = int(sys.argv[1])
sp = load_species("hinoki")
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
lat = build_lattice(sp, 0.3, n, seed=1)
dt = time.perf_counter() - t
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"budget": n, "nodes": lat.n_nodes, "springs": lat.n_springs, "rings": lat.n_rings,
                  "seconds": round(dt, 2), "peak_rss_mb": round(peak / 1024, 1),
                  "import_rss_mb": round(base / 1024, 1)}))
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="2000,20000,200000,1000000")
    args = ap.parse_args()
    print(f"{'budget':>9} {'nodes':>9} {'springs':>9} {'rings':>5} {'seconds':>8} {'peak MB':>8}")
    for n in args.sizes.split(","):
        out = subprocess.run([sys.executable, "-c", CHILD, n], capture_output=True, text=True, check=True)
        r = json.loads(out.stdout)
        print(f"{r['budget']:>9} {r['nodes']:>9} {r['springs']:>9} {r['rings']:>5} "
              f"{r['seconds']:>8.2f} {r['peak_rss_mb']:>8.0f}")
    print("target: 1,000,000 nodes in < 30 s and < 2048 MB peak")


if __name__ == "__main__":
    main()
