"""No hang from any accepted input: values that used to loop forever or end in an
internal error are refused with one line and exit code 2 within seconds (a real
CLI process under a timeout); the edges of the ranges run."""

import subprocess
import sys
import time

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


@pytest.mark.parametrize("args,name,before", FORMERLY, ids=[" ".join(a) for a, _, _ in FORMERLY])
def test_formerly_hanging_or_crashing_values_are_one_line_and_exit_2(args, name, before, tmp_path):
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "woodgen_cli", "simulate", "--nodes", "2000", "--sections", "3",
                        *args], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    seconds = time.monotonic() - t0
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (before, r.stderr[-500:])
    assert len(lines) == 1 and lines[0].startswith(f"woodgen: error: {name} must be in"), r.stderr
    assert "internal error" not in r.stderr and r.stdout == ""
    assert seconds < 30, seconds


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
