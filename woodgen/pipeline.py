"""One asset from one spec: lattice -> simulate -> cracks -> mesh -> appearance -> export.

:func:`generate` is what ``woodgen generate`` and every batch task call, so the
same spec gives byte-identical files however it is run. Outputs are checked
(known extension, writable folder) before any work starts.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from .errors import SpecError, WoodgenError
from .io import Staging, check_writable, sha256_file

STAGES = ("lattice", "simulate", "cracks", "mesh", "appearance", "export")


def check_outputs(outputs, spec=None) -> list[Path]:
    """Validate output paths up front: known extension, existing folder that takes
    files and has space, and no output writing a file another one writes (the
    output itself, a payload layer, a textures folder: what each writes depends
    on ``spec``, by default :class:`~woodgen.spec.Spec`'s defaults). ``outputs``
    is a list of paths or one path. Raises :class:`WoodgenError`
    (:class:`TypeError` for something not a path)."""
    from .errors import SpecTypeError
    from .export import check_collisions, check_extension
    from .spec import Spec

    if isinstance(outputs, (str, os.PathLike)):
        outputs = [outputs]
    try:
        paths = [Path(p) for p in outputs]
    except TypeError:
        raise SpecTypeError(f"outputs must be a path or a list of paths, got {outputs!r:.60}") from None
    if not paths:
        raise WoodgenError("no output given")
    for p in paths:
        check_extension(p)
        check_writable(p)
    check_collisions(paths, Spec() if spec is None else spec)
    return paths


class _Stages:
    """Runs the pipeline's stages one after the other, reporting progress and
    timing each (``seconds``)."""

    def __init__(self, progress):
        self.report = progress or (lambda *a: None)
        self.seconds = {}

    def __call__(self, stage: str, work):
        t = time.perf_counter()
        self.report(stage, 0, 1)
        out = work()
        self.report(stage, 1, 1)
        self.seconds[stage] = time.perf_counter() - t
        return out


def _look_request(writers, topo, result, meshes, spec, section, age):
    """The union of what the outputs of one topology need of the appearance stage."""
    from .appearance.stage import LookRequest

    request = LookRequest()
    for _, ex, tp in writers:
        if tp == topo:
            request = request | ex.look_request(result, meshes, spec, section, age)
    return request


def _export(writers, meshes, looks, spec, result, section, age, report) -> list:
    """Write every output; [{path, bytes, sha256}] of every file written. Each
    output (and its side files) goes to a staging folder next to it and moves
    into place only when all are written: together or not at all."""
    written = []
    with Staging() as staging:
        staged_files = []
        for n, (p, ex, topo) in enumerate(writers):
            report("export", n, len(writers))
            staged = staging.stage(p)
            try:
                files = ex.write(meshes[topo], spec, staged, result=result, look=looks[topo],
                                 section=section, age=age)
            except OSError as exc:  # a side file (a texture) the exporter wrote itself
                from .io import write_error

                raise write_error(exc.filename or staged, exc) from None
            # An exporter returns every file it wrote: the output, then side files.
            staged_files += [Path(x) for x in files]
        staging.commit()
        for f in (staging.final(x) for x in staged_files):
            written.append({"path": str(f), "bytes": f.stat().st_size, "sha256": sha256_file(f)})
    return written


def check_static(spec, section=None, age=None) -> None:
    """Validate ``generate``'s ``section`` / ``age`` against the spec (the same
    checks and messages as the CLI's ``--section`` / ``--age``)."""
    import math
    import numbers

    from .errors import SpecTypeError

    if section is not None and age is not None:
        raise SpecError("give either --section or --age, not both")
    if section is not None:
        if not isinstance(section, numbers.Integral) or isinstance(section, bool):
            raise SpecTypeError(f"section must be a whole number, got {section!r:.40}")
        if not 0 <= section <= spec.sections:
            raise SpecError(f"--section must be in [0, {spec.sections}], got {section}")
    if age is not None:
        if not isinstance(age, numbers.Real) or isinstance(age, bool):
            raise SpecTypeError(f"age must be a number, got {age!r:.40}")
        if not (math.isfinite(age) and 0 <= age <= spec.years):
            raise SpecError(f"--age must be in [0, {spec.years:g}] years, got {age:g}")


def generate(spec, outputs, progress=None, section: int | None = None,
             age: float | None = None) -> dict:
    """Simulate ``spec`` once and write every output from that one simulation.

    Parameters
    ----------
    spec : Spec
    outputs : list of paths
        Format by extension (:data:`woodgen.export.EXTENSIONS`).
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
    from .spec import require_spec

    require_spec(spec, "generate")
    check_static(spec, section, age)
    paths = check_outputs(outputs, spec)

    from .appearance.stage import look
    from .simulation.cracks import classify
    from .export import exporter_for
    from .simulation.lattice import lattice_for
    from .mesh.builder import build_meshes
    from .simulation.run import simulate

    run = _Stages(progress)
    lattice = run("lattice", lambda: lattice_for(spec))
    result = run("simulate", lambda: simulate(
        spec, lattice=lattice, progress=lambda k, n: run.report("simulate", k, n), classify=False))
    run("cracks", lambda: classify(result))
    writers = [(p, ex, ex.topology(spec) or spec.topology) for p in paths for ex in [exporter_for(p)]]
    topologies = sorted({topo for _, _, topo in writers})
    meshes = run("mesh", lambda: {topo: build_meshes(result, spec, topology=topo) for topo in topologies})
    # every output says what it needs of the look; one look a topology, so a
    # texture set two outputs share is baked once
    looks = run("appearance", lambda: {
        topo: look(result, meshes[topo], spec, _look_request(writers, topo, result, meshes[topo], spec,
                                                             section, age))
        for topo in topologies})
    written = run("export", lambda: _export(writers, meshes, looks, spec, result, section, age, run.report))
    timings = run.seconds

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
