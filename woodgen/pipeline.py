"""One asset from one spec: lattice -> simulate -> mesh -> export.

:func:`generate` is what ``woodgen generate`` and every batch task call, so the
same spec gives byte-identical files however it is run. Outputs are checked
(known extension, writable folder) before any work starts.
"""

from __future__ import annotations

import time
from pathlib import Path

from .errors import WoodgenError
from .io import check_writable, sha256_file

STAGES = ("lattice", "simulate", "mesh", "export")


def check_outputs(outputs) -> list[Path]:
    """Validate output paths up front: known extension, existing writable folder,
    no duplicates. Raises :class:`WoodgenError`."""
    from .export import exporter_for

    paths = [Path(p) for p in outputs]
    if not paths:
        raise WoodgenError("no output given")
    seen = set()
    for p in paths:
        exporter_for(p)
        check_writable(p)
        key = p.resolve()
        if key in seen:
            raise WoodgenError(f"output {p} given twice")
        seen.add(key)
    return paths


def generate(spec, outputs, progress=None, section: int | None = None,
             age: float | None = None) -> dict:
    """Simulate ``spec`` once and write every output from that one simulation.

    Parameters
    ----------
    spec : Spec
    outputs : list of paths
        Format by extension (``.usda``, ``.usdc``, ``.usdz``, ``.glb``).
    progress : callable(stage: str, done: float, total: float), optional
        Called as work advances (stages :data:`STAGES`).
    section, age : optional
        Write one static asset instead of the animation, in every format (USD
        and glTF): the Section index or the age in years (nearest Section, the
        earlier one on a tie).

    Returns
    -------
    dict
        ``outputs`` (path, bytes, sha256), ``timings`` (seconds per stage),
        ``cracks`` (statistics of the last Section), ``spec`` and ``input_hash``.
    """
    paths = check_outputs(outputs)

    from .export import exporter_for
    from .lattice import lattice_for
    from .mesh import build_meshes
    from .simulation import simulate

    report = progress or (lambda *a: None)
    timings = {}

    t = time.perf_counter()
    report("lattice", 0, 1)
    lattice = lattice_for(spec)
    report("lattice", 1, 1)
    timings["lattice"] = time.perf_counter() - t

    t = time.perf_counter()
    result = simulate(spec, lattice=lattice,
                      progress=lambda k, n: report("simulate", k, n))
    timings["simulate"] = time.perf_counter() - t

    writers = [(p, *exporter_for(p, spec)) for p in paths]
    topologies = sorted({topo or spec.topology for _, _, topo in writers})
    t = time.perf_counter()
    meshes = {}
    for n, topo in enumerate(topologies):
        report("mesh", n, len(topologies))
        meshes[topo] = build_meshes(result, spec, topology=topo)
    report("mesh", 1, 1)
    timings["mesh"] = time.perf_counter() - t

    t = time.perf_counter()
    written = []
    for n, (p, write, topo) in enumerate(writers):
        report("export", n, len(writers))
        kwargs = {"section": section, "age": age}
        if p.suffix.lower() == ".glb":
            kwargs["mode"] = spec.gltf_mode
        files = write(p, result, meshes[topo or spec.topology], spec, **kwargs)
        # An exporter may write side files (a USD payload layer) and returns them all.
        for f in ([Path(x) for x in files] if files else [p]):
            written.append({"path": str(f), "bytes": f.stat().st_size, "sha256": sha256_file(f)})
    report("export", 1, 1)
    timings["export"] = time.perf_counter() - t

    last = result.states[-1].summary()
    return {
        "outputs": written,
        "timings": {k: round(v, 3) for k, v in timings.items()},
        "nodes": lattice.n_nodes,
        "cracks": {"by_kind": last["cracks"], "total_length_m": last["crack_length_m"],
                   "widest_opening_mm": last["widest_opening_mm"],
                   "broken_springs": last["broken_springs"]},
        "spec": spec.to_dict(),
        "input_hash": spec.input_hash(),
    }
