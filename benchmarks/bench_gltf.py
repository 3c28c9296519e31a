"""glTF export size and speed: write static / nodes / morph files of a synthetic
log mesh (V vertices x S Sections), print bytes, seconds, and the Khronos
validator's verdict and time.

Usage: python benchmarks/bench_gltf.py [--vertices 10000] [--sections 60]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_gltf import fake_result, synthetic_sequence  # noqa: E402

from woodgen.export import gltf  # noqa: E402
from woodgen.tools.gltf_validator import validate_gltf_file  # noqa: E402
from woodgen.spec import Spec  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vertices", type=int, default=10_000)
    ap.add_argument("--sections", type=int, default=60)
    a = ap.parse_args()
    # trimesh's cylinder has 2 * segments + 2 vertices
    segments = max(8, (a.vertices - 2) // 2)
    times = list(np.linspace(0, 5, a.sections))
    seq = synthetic_sequence(times=times, segments=segments)
    V = len(seq.meshes[0].vertices)
    spec = Spec(sections=a.sections - 1, years=5.0, nodes=3000)
    res = fake_result(times)
    print(f"{V} vertices, {len(seq.meshes[0].faces)} triangles, {a.sections} Sections")
    with tempfile.TemporaryDirectory() as d:
        for name, kw in [("static", dict(section=a.sections - 1)), ("nodes", dict(max_sections=None)),
                         ("nodes_u8", dict(max_sections=None, colour_bits=8)),
                         ("morph", dict(mode="morph", max_sections=None))]:
            p = Path(d) / f"{name}.glb"
            t = time.perf_counter()
            gltf.write(seq, spec, p, result=res, **kw)
            tw = time.perf_counter() - t
            t = time.perf_counter()
            avail, problems = validate_gltf_file(p)
            tv = time.perf_counter() - t
            verdict = ("clean" if not problems else f"{len(problems)} problems") if avail else "validator unavailable"
            print(f"{name:9s} {p.stat().st_size / 1e6:8.2f} MB  write {tw:6.2f} s  "
                  f"validator {tv:6.2f} s: {verdict}")


if __name__ == "__main__":
    main()
