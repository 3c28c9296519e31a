"""``woodgen simulate``: dry and crack a log's cross-section, report per Section.

With ``--json`` prints one JSON object: the lattice size, the solver tolerance and,
per Section, time (years), broken springs, cracks by kind, widest opening (mm),
mean moisture content (%), seconds; then the solver's work (``solver``: solves, CG
iterations, applications of the factor, corrections, projections, builds, local
updates) and where the time went (``timings``, seconds by kind of work). Without
it, a readable table (and a progress bar on a terminal) ending with the time by
kind of work.
"""

from __future__ import annotations

import json
import sys


from .common import add_spec_flags, spec_from_args

_FLAGS = ("species", "diameter", "years", "sections", "nodes", "seed", "schedule", "climate",
          "emc", "ring_boundary_strength", "fracture")


def register(sub):
    p = sub.add_parser("simulate", help="simulate drying and cracking; print per-Section results")
    add_spec_flags(p, only=_FLAGS, preset=True)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from woodgen.simulation.run import simulate  # here, not at the top: `woodgen --help` stays light
    from woodgen.simulation.states import CRACK_KINDS
    spec = spec_from_args(args)
    progress = None
    bar = None
    if not args.json and sys.stderr.isatty():
        try:
            from rich.progress import Progress

            bar = Progress(transient=True)
            bar.start()
            task = bar.add_task("simulating", total=spec.sections)

            def progress(i, n):
                bar.update(task, completed=i)
        except ImportError:  # pragma: no cover - rich is a dependency
            bar = None
    try:
        res = simulate(spec, progress=progress)
    finally:
        if bar is not None:
            bar.stop()
    if args.json:
        out = {"spec": spec.to_dict(), "lattice": {"nodes": res.lattice.n_nodes,
                                                   "springs": res.lattice.n_springs,
                                                   "rings": res.lattice.n_rings},
               "tolerance": res.tolerance, "seconds": round(res.seconds, 3),
               "sections": [_row(s) for s in res.states],
               "solver": res.solver_stats, "timings": res.timings}
        print(json.dumps(out, sort_keys=True))
        return 0
    lat = res.lattice
    print(f"{spec.species}, diameter {spec.diameter:g} m, {spec.years:g} years, {spec.schedule} schedule, "
          f"{spec.resolved_fracture()} springs: "
          f"{lat.n_nodes} nodes, {lat.n_springs} springs, {lat.n_rings} rings, "
          f"{res.states[-1].n_steps} mechanical step(s) a Section")  # sections >= 1 (spec)
    head = f"{'sec':>4} {'years':>6} {'broken':>7} " + " ".join(f"{k[:6]:>6}" for k in CRACK_KINDS) + \
        f" {'soft':>6} {'widest mm':>9} {'MC %':>6} {'resid':>8} {'s':>6}"
    print(head)
    for s in res.states:
        r = _row(s)
        mc = "-" if r["mean_moisture_pct"] is None else f"{r['mean_moisture_pct']:.1f}"
        print(f"{r['section']:>4} {r['time_years']:>6.2f} {r['broken_springs']:>7} " +
              " ".join(f"{r['cracks'][k]:>6}" for k in CRACK_KINDS) +
              f" {r['softening_springs']:>6} {r['widest_opening_mm']:>9.3f} {mc:>6} {r['residual']:>8.1e} {r['seconds']:>6.2f}")
    print(f"total {res.seconds:.1f} s, tolerance {res.tolerance:g}")
    parts = sorted(((k, v) for k, v in res.timings.items() if k != "total"), key=lambda kv: -kv[1])
    print("time by kind of work: " + ", ".join(f"{k} {v:.2f} s" for k, v in parts if v >= 0.005))
    return 0


def _row(state) -> dict:
    d = state.summary()
    mc = d["mean_moisture_pct"]
    if mc != mc:  # NaN: thesis schedule has no moisture field
        d["mean_moisture_pct"] = None
    return d
