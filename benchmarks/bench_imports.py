"""Start-up cost of the CLI: `woodgen species`, `woodgen --help` and a usage
error, each as a fresh process, against `python -c pass` in the same run (the
interpreter's own start-up). Target: `woodgen species` under 0.5 s wall.
Run:  .venv/bin/python benchmarks/bench_imports.py [--repeat 7]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path


def wall(cmd: list[str], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    exe = shutil.which("woodgen", path=str(Path(sys.executable).parent)) or "woodgen"
    base = wall([sys.executable, "-c", "pass"], args.repeat)
    print(f"python -c pass: {base:.3f} s (median of {args.repeat})")
    for argv in (["species"], ["--help"], ["generate", "--diameter", "-1"]):
        t = wall([exe, *argv], args.repeat)
        line = f"woodgen {' '.join(argv)}: {t:.3f} s ({t / base:.1f}x python -c pass)"
        if argv == ["species"]:
            line += f"; target under 0.5 s: {'met' if t < 0.5 else 'NOT met'}"
        print(line)
    out = subprocess.run([sys.executable, "-c", "import sys, woodgen; print(' '.join(sorted(m for m in "
                          "('numba', 'pyamg', 'pxr', 'scipy', 'manifold3d', 'trimesh') if m in sys.modules)))"],
                         capture_output=True, text=True)
    print(f"heavy modules loaded by `import woodgen`: {out.stdout.strip() or 'none'}")


if __name__ == "__main__":
    main()
