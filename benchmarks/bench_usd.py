"""USD export and validation: time and file size on synthetic logs.

Synthetic meshes (tests/conftest_usd.py: a shrinking cylinder with a fake crack)
stand in for the mesh builder so the exporter is measured alone. Prints one line
per case: vertices/Section, Sections, format, write seconds, validate seconds,
file MB. Run:  /work/venv/bin/python benchmarks/bench_usd.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from conftest_usd import synthetic_result, synthetic_sequence  # noqa: E402
from woodgen import Spec  # noqa: E402
from woodgen.export import usd  # noqa: E402
from woodgen.export.usd import payload_path  # noqa: E402
from woodgen.tools.validate import validate_file  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    cases = [(256, 20)] if args.quick else [(256, 60), (2048, 60), (8192, 60)]
    print(f"{'segments':>8} {'verts':>7} {'tris':>7} {'S':>3} {'topology':>8} {'file':>14} "
          f"{'write s':>8} {'valid s':>8} {'MB':>8}")
    with tempfile.TemporaryDirectory() as d:
        for segments, n in cases:
            for topo in ("stable", "varying"):
                seq = synthetic_sequence(n, 5.0, topology=topo, segments=segments)
                spec = Spec(nodes=2000, sections=n - 1, years=5.0, topology=topo,
                            age_variants=(0, 1, 5))
                res = synthetic_result(spec, seq)
                for name, kw in (("x.usdc", {}), ("x.usda", {}), ("x.usdz", {}),
                                 ("p.usdc", {"layout": "payload"})):
                    s = spec.replace(**kw) if kw else spec
                    p = Path(d) / name
                    t = time.perf_counter()
                    usd.write(seq, s, p, result=res)
                    tw = time.perf_counter() - t
                    t = time.perf_counter()
                    problems = validate_file(p)
                    tv = time.perf_counter() - t
                    size = p.stat().st_size + (payload_path(p).stat().st_size if kw else 0)
                    m = seq.meshes[-1]
                    label = name + (" (payload)" if kw else "")
                    print(f"{segments:>8} {len(m.vertices):>7} {len(m.faces):>7} {n:>3} {topo:>8} "
                          f"{label:>14} {tw:>8.2f} {tv:>8.2f} {size / 1e6:>8.2f}"
                          + ("" if not problems else f"  PROBLEMS: {problems[:2]}"))


if __name__ == "__main__":
    main()
