"""Batch throughput (target: 20 small assets, 50,000 nodes, 24 Sections,
USD; the 2-worker run at least 1.7x the 1-worker run).

    python benchmarks/bench_batch.py [--assets 20] [--nodes 50000] [--sections 24]
"""

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from woodgen.farm import load_farm, run_batch


def farm_text(n_assets, nodes, sections):
    return (f'name = "{{species}}_s{{seed}}"\nformats = ["usdc"]\ncount = {n_assets}\nseed = 3\n'
            f'[base]\nnodes = {nodes}\nsections = {sections}\nyears = 3.0\n')


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--assets", type=int, default=20)
    ap.add_argument("--nodes", type=int, default=50_000)
    ap.add_argument("--sections", type=int, default=24)
    ap.add_argument("--workers", default="1,2")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="woodgen-bench-"))
    (work / "farm.toml").write_text(farm_text(args.assets, args.nodes, args.sections))
    farm = load_farm(work / "farm.toml")
    rates = {}
    for w in [int(x) for x in args.workers.split(",")]:
        out = work / f"out{w}"
        t = time.perf_counter()
        results = run_batch(farm, out, workers=w)
        dt = time.perf_counter() - t
        assert all(r["status"] == "made" for r in results), results
        rates[w] = len(results) / dt * 60
        print(f"{w} worker(s): {len(results)} assets in {dt:.1f} s = {rates[w]:.2f} assets/min")
    if 1 in rates and 2 in rates:
        print(f"2-worker / 1-worker throughput: {rates[2] / rates[1]:.2f}x (target >= 1.7x)")
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
