"""Benchmarks of the drying and cracking simulation (prints figures, asserts nothing).

Usage::

    python benchmarks/bench_simulation.py            # speed-up + 50k x 60 + 200k x 120
    python benchmarks/bench_simulation.py --million  # also 1,000,000 nodes x 24 Sections (hours)
    python benchmarks/bench_simulation.py --only 1m-1y  # 1,000,000 nodes, first year, 12 Sections
    python benchmarks/bench_simulation.py --only speedup
    python benchmarks/bench_simulation.py --only resolution  # 10k/20k/50k x 24, cohesive and brittle
    python benchmarks/bench_simulation.py --only sections    # crack length vs Section count, 2 time steppings

Figures: wall and CPU seconds, peak resident memory (resource.getrusage), crack
statistics of each run, and the speed-up of the AMG-CG equilibrium solve over the
plain explicit relaxation (the thesis's method) on the same 5,000-node lattice
(the default preconditioner at that size: a sparse Cholesky factor),
measured in the same run. The machine has 2 cores shared with other jobs: the
CPU seconds are the steadier figure.

Targets: 50,000 x 60 < 20 s; 200,000 x 120 < 120 s; 1,000,000 completes.
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

import woodgen
from woodgen.simulation import _solver_kernels as SK
from woodgen.simulation.lattice import build_lattice
from woodgen.simulation.options import Numerics
from woodgen.simulation.run import EquilibriumSolver, directional_shrinkage
from woodgen.spec import Spec


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def child_cpu() -> float:
    """CPU seconds of the finished child processes (the moisture process)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def child_peak_mb() -> float:
    """Peak resident memory of the largest finished child (the moisture process;
    it counts the pages it shares with its parent after the fork)."""
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0


def speedup(nodes: int = 5000) -> None:
    sp = woodgen.load_species("hinoki")
    lat = build_lattice(sp, 0.3, nodes, 1)
    solver = EquilibriumSolver(lat)
    k = lat.stiffness.copy()
    g = -0.5 * directional_shrinkage(lat, sp.shrinkage_radial, sp.shrinkage_tangential) * lat.rest_length
    u0 = np.zeros((lat.n_nodes, 2))
    # warm up numba and pyamg
    SK.relax_explicit(u0, lat.springs, solver.n, k, g, 1.0, 2, 0.99, solver.reg)
    t = time.perf_counter()
    solver.set_stiffness(k, rebuild=True)
    u_fast, res = solver.solve(k, g, u0)
    t_fast = time.perf_counter() - t
    f_tol = Numerics().tolerance * solver.f_typ
    t = time.perf_counter()
    u_ref, its, fmax = SK.relax_explicit(u0, lat.springs, solver.n, k, g, f_tol, 2_000_000, 0.995, solver.reg)
    t_ref = time.perf_counter() - t
    kind = "Cholesky-preconditioned CG" if solver.direct else "AMG-CG"
    print(f"[speedup] {lat.n_nodes} nodes: {kind} solve (incl. factor/setup) {t_fast:.3f} s, residual {res:.2e}; "
          f"explicit relaxation {t_ref:.3f} s, {its} steps, residual {fmax / solver.f_typ:.2e}; "
          f"speed-up x{t_ref / t_fast:.1f}; max |du| / max|u| = "
          f"{np.abs(u_fast - u_ref).max() / np.abs(u_ref).max():.2e}")


#: Wall-time targets, seconds, by (nodes, Sections).
TARGETS = {(50_000, 60): 20.0, (200_000, 120): 120.0}


def print_timings(label: str, res, target: float | None = None) -> None:
    """Where the run's wall time went (``res.timings``), and how the work of the
    factor alone (its applications, first analysis and refactorisations, which
    no faster vector code removes at these counts) compares with the target."""
    t = res.timings
    total = max(t["total"], 1e-12)
    parts = sorted(((k, v) for k, v in t.items() if k != "total"), key=lambda kv: -kv[1])
    print(f"[{label}] time by kind of work: " + ", ".join(f"{k} {v:.1f} s ({v / total:.0%})" for k, v in parts))
    st = res.solver_stats
    factor = t["factor applications"] + t["first analysis"] + t["refactorisations"]
    line = (f"[{label}] the factor's work: {st['applications']} applications at "
            f"{1e3 * t['factor applications'] / max(st['applications'], 1):.1f} ms, "
            f"{st['preconditioner_builds']} builds ({t['first analysis']:.1f} s first, "
            f"{1e3 * t['refactorisations'] / max(st['preconditioner_builds'] - 1, 1):.0f} ms each after), "
            f"{factor:.1f} s in all")
    if target is not None:
        line += f"; with the set-up and the local updates {factor + t['set-up'] + t['local updates']:.1f} s, " \
                f"against the target of {target:.0f} s for the whole run"
    print(line)


def run(nodes: int, sections: int, label: str, fracture: str | None = None, years: float = 5.0) -> None:
    spec = Spec(species="hinoki", diameter=0.3, years=years, sections=sections, nodes=nodes, seed=1,
                fracture=fracture)
    w0, c0, cc0 = time.perf_counter(), time.process_time(), child_cpu()

    def progress(i, n):
        if n >= 100 or nodes >= 500_000 or i == n:
            print(f"[{label}]   Section {i}/{n} at {time.perf_counter() - w0:.0f} s, "
                  f"peak RSS {peak_mb():.0f} MB", flush=True)

    res = woodgen.simulate(spec, progress)
    wall, cpu, ccpu = time.perf_counter() - w0, time.process_time() - c0, child_cpu() - cc0
    lat = res.lattice
    last = res.states[-1]
    kinds = {}
    for c in last.cracks:
        kinds[c.kind] = kinds.get(c.kind, 0) + 1
    tl = sorted((c.total_length for c in last.cracks), reverse=True)
    sp_ = lat.springs[last.broken]

    def density(zone):
        return (zone[sp_[:, 0]] & zone[sp_[:, 1]]).sum() / lat.node_area[zone].sum()

    widest = max((float(c.width.max()) for c in last.cracks), default=0.0)
    print(f"[{label}] {lat.n_nodes} nodes x {sections} Sections: wall {wall:.1f} s, CPU {cpu:.1f} s "
          f"+ {ccpu:.1f} s in the moisture process (simulate() {res.seconds:.1f} s), "
          f"peak RSS {peak_mb():.0f} MB (moisture process {child_peak_mb():.0f} MB); solves "
          f"{sum(s.n_solves for s in res.states)}, {res.solver_stats}")
    length = {}
    for c in last.cracks:
        length[c.kind] = length.get(c.kind, 0.0) + c.total_length
    total = sum(length.values())
    print(f"[{label}] crack length {total:.2f} m (" + ", ".join(
        f"{k} {v / max(total, 1e-12):.0%}" for k, v in sorted(length.items())) + ")")
    print(f"[{label}] broken {int(last.broken.sum())}, cracks {len(last.cracks)} {kinds}, "
          f"top-8 share of crack length {sum(tl[:8]) / max(sum(tl), 1e-12):.2f}, widest {widest * 1e3:.2f} mm, "
          f"broken per m^2 sapwood {density(~lat.heartwood):.0f} / heartwood {density(lat.heartwood):.0f}, "
          f"max residual {max(s.residual for s in res.states):.1e}, mean MC {last.mc_mean * 100:.1f} %")
    secs = res.states[1:]
    quiet = [s.seconds for s in secs if s.n_breaks == 0]
    slow = sorted(secs, key=lambda s: -s.seconds)[:3]
    print(f"[{label}] Sections with no break: {len(quiet)}, median {np.median(quiet) if quiet else float('nan'):.2f} s; "
          f"slowest: " + ", ".join(f"S{s.index} {s.seconds:.1f} s ({s.n_breaks} breaks, {s.n_solves} solves)"
                                   for s in slow) +
          f"; Sections with breaks hold {sum(s.seconds for s in secs if s.n_breaks) / max(sum(s.seconds for s in secs), 1e-12):.0%} of the time")
    print_timings(label, res, TARGETS.get((nodes, sections)) if years == 5.0 else None)


def sections(nodes: int = 10_000, seeds=(1, 2, 3, 4, 5), counts=(24, 120)) -> None:
    """Mean crack length against the number of Sections (default hinoki), for one
    mechanical step a Section and for the current monthly steps: each an
    Options."""
    from woodgen.simulation.options import Options

    schemes = {"one step a Section": Options.of(mech_step_days=None),
               "monthly steps (current)": Options()}
    for name, opt in schemes.items():
        means = []
        for n_sec in counts:
            lengths = []
            for seed in seeds:
                spec = Spec(species="hinoki", diameter=0.3, years=5, sections=n_sec, nodes=nodes, seed=seed)
                res = woodgen.simulate(spec, options=opt)
                lengths.append(sum(c.total_length for c in res.states[-1].cracks))
            means.append(float(np.mean(lengths)))
            print(f"[sections] {name}: {n_sec} Sections, seeds {seeds}: "
                  + ", ".join(f"{x:.3f}" for x in lengths) + f" m, mean {means[-1]:.3f} m", flush=True)
        print(f"[sections] {name}: {counts[-1]} vs {counts[0]} Sections {means[-1] / means[0] - 1:+.1%}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--million", action="store_true")
    ap.add_argument("--only", choices=("speedup", "50k", "200k", "1m", "1m-1y", "resolution", "sections"))
    a = ap.parse_args()
    todo = [a.only] if a.only else ["speedup", "50k", "200k"] + (["1m"] if a.million else [])
    for item in todo:
        if item == "speedup":
            speedup()
        elif item == "50k":
            run(50_000, 60, "50k")
        elif item == "200k":
            run(200_000, 120, "200k")
        elif item == "resolution":
            # crack statistics against lattice resolution, cohesive and brittle springs
            for fracture in ("cohesive", "brittle"):
                for nodes in (10_000, 20_000, 50_000):
                    run(nodes, 24, f"{fracture} {nodes // 1000}k", fracture)
        elif item == "sections":
            sections()
        elif item == "1m":
            run(1_000_000, 24, "1m")  # the default 24 Sections
        elif item == "1m-1y":
            run(1_000_000, 12, "1m 1y", years=1.0)  # the first (busiest) year, monthly Sections


if __name__ == "__main__":
    main()
