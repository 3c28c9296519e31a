"""No hang from any accepted input: values that used to loop forever or end in an
internal error are refused with one line and exit code 2 within seconds (in a real
CLI process under a timeout, one for all the values); the edges of the ranges run."""

import subprocess
import sys

import pytest

import woodgen
from woodgen.errors import SpecError
from woodgen.simulation.options import Options
from woodgen.spec import DIAMETER_RANGE, MIN_RING_BOUNDARY_STRENGTH, Spec

# value -> what it used to do (2,000 nodes, 3 Sections)
FORMERLY = [
    (["--diameter", "1e-300"], "diameter", "looped forever building the lattice"),
    (["--diameter", "1e-310"], "diameter", "looped forever building the lattice"),
    (["--diameter", "1e-150"], "diameter", "moisture solve did not converge"),
    (["--diameter", "1e-50"], "diameter", "singular Cholesky factor"),
    (["--diameter", "0.019"], "diameter", "below the ring-resolved range"),
    (["--ring-boundary-strength", "1e-20"], "ring_boundary_strength", "never finished the solve"),
    (["--ring-boundary-strength", "1e-6"], "ring_boundary_strength", "never finished the solve"),
    (["--ring-boundary-strength", "1e-3"], "ring_boundary_strength", "breaking cascade of minutes"),
    (["--ring-boundary-strength", "1e-300"], "ring_boundary_strength", "ZeroDivisionError in CG"),
    (["--fracture", "brittle", "--ring-boundary-strength", "1e-20"], "ring_boundary_strength",
     "never finished the solve"),
    (["--schedule", "thesis", "--diameter", "1e-300"], "diameter", "looped forever building the lattice"),
]


#: One fresh Python runs ``woodgen simulate`` (``woodgen_cli.main.main``) on each
#: value in turn, standard output and error sent to files per value at the file
#: descriptors, and prints per value the exit code and the seconds it took.
#: One process start for all the values instead of one each (~2-3 s each on 2
#: cores), still a real CLI process under a timeout, so a value that hangs fails
#: the tests instead of hanging the suite.
RUNNER = """
import json, os, sys, time
from woodgen_cli.main import main

folder, cases = sys.argv[1], json.loads(sys.argv[2])
rows = []
for i, args in enumerate(cases):
    out, err = (os.path.join(folder, f"{i}.{n}") for n in ("out", "err"))
    sys.stdout.flush(), sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    fo, fe = os.open(out, os.O_WRONLY | os.O_CREAT), os.open(err, os.O_WRONLY | os.O_CREAT)
    os.dup2(fo, 1), os.dup2(fe, 2)
    t0 = time.monotonic()
    try:
        code = main(["simulate", "--nodes", "2000", "--sections", "3", *args])
    finally:
        sys.stdout.flush(), sys.stderr.flush()
        os.dup2(saved[0], 1), os.dup2(saved[1], 2)
        os.close(fo), os.close(fe)
    rows.append({"code": code, "seconds": time.monotonic() - t0, "out": out, "err": err})
print(json.dumps(rows))
"""


@pytest.fixture(scope="module")
def formerly(tmp_path_factory):
    import json

    folder = tmp_path_factory.mktemp("limits")
    cwd = tmp_path_factory.mktemp("cwd")
    r = subprocess.run([sys.executable, "-c", RUNNER, str(folder), json.dumps([a for a, _, _ in FORMERLY])],
                       capture_output=True, text=True, cwd=cwd, timeout=60 + 30 * len(FORMERLY))
    assert r.returncode == 0, r.stderr[-2000:]
    rows = json.loads(r.stdout)
    assert list(cwd.iterdir()) == []  # nothing written
    return {tuple(a): row for (a, _, _), row in zip(FORMERLY, rows)}


@pytest.mark.parametrize("args,name,before", FORMERLY, ids=[" ".join(a) for a, _, _ in FORMERLY])
def test_formerly_hanging_or_crashing_values_are_one_line_and_exit_2(args, name, before, formerly):
    from pathlib import Path

    row = formerly[tuple(args)]
    stdout, stderr = Path(row["out"]).read_text(), Path(row["err"]).read_text()
    lines = stderr.strip().splitlines()
    assert row["code"] == 2, (before, stderr[-500:])
    assert len(lines) == 1 and lines[0].startswith(f"woodgen: error: {name} must be in"), stderr
    assert "internal error" not in stderr and stdout == ""
    assert row["seconds"] < 30, row["seconds"]


def test_range_edges_are_accepted_and_the_reason_is_named():
    lo, hi = DIAMETER_RANGE
    assert Spec(diameter=lo).diameter == lo and Spec(diameter=hi).diameter == hi
    assert Spec(ring_boundary_strength=MIN_RING_BOUNDARY_STRENGTH).ring_boundary_strength == 0.01
    with pytest.raises(SpecError, match="too few growth rings"):
        Spec(diameter=0.5 * lo)
    with pytest.raises(SpecError, match="carry nothing"):
        Spec(ring_boundary_strength=0.5 * MIN_RING_BOUNDARY_STRENGTH)
    with pytest.raises(SpecError, match=r"must be in \[0.02, 3\] m, got 3.1$"):
        Spec(diameter=3.1)


def test_the_smallest_log_with_the_weakest_boundaries_runs():
    """Both lower edges at once, and the species' extremes that stress the
    solvers most (fast diffusion, weak and brittle wood): the run ends well inside
    its iteration budget."""
    spec = Spec(nodes=2000, sections=2, years=0.5, seed=3, diameter=DIAMETER_RANGE[0],
                ring_boundary_strength=MIN_RING_BOUNDARY_STRENGTH,
                species_overrides={"diffusivity": 1e-8, "tensile_perp": 0.5e6, "fracture_energy": 20.0})
    res = woodgen.simulate(spec, options=Options.of(moisture_process=False))
    assert len(res.states) == 3 and res.states[-1].residual <= res.tolerance
