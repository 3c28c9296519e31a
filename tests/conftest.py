"""Fixtures shared by the solver tests, and runs several test modules read."""

import numpy as np
import pytest

import woodgen
from woodgen.simulation.lattice import build_lattice
from woodgen.simulation.run import EquilibriumSolver, directional_shrinkage


@pytest.fixture(scope="module")
def small():
    """A 2,000-node lattice, its solver, spring constants with 2 % broken, and an
    anisotropic shrink load: (lattice, solver, k, g)."""
    lat = build_lattice(woodgen.load_species("hinoki"), 0.1, 2000, 5)
    solver = EquilibriumSolver(lat)
    rng = np.random.default_rng(0)
    k = lat.stiffness.copy()
    k[rng.random(lat.n_springs) < 0.02] = 0.0      # a few broken springs
    full = directional_shrinkage(lat, 0.034, 0.064)
    g = -0.3 * full * lat.rest_length                # anisotropic shrink, some heterogeneity
    return lat, solver, k, g


@pytest.fixture(scope="session")
def default_run_3000():
    """The default preset (hinoki, moisture schedule) on 3,000 nodes x 12 Sections
    over 5 years, seed 1: simulated once for the modules that only read it
    (test_simulation's moist_run, test_cracks' run). Do not modify it."""
    from woodgen.spec import Spec

    return woodgen.simulate(Spec(nodes=3000, sections=12, years=5, seed=1))


@pytest.fixture
def cli(capfd, monkeypatch):
    """``woodgen ...`` run in this process (``woodgen_cli.main.main``) in folder
    ``cwd``: ``cli("generate", "-o", "a.usda", cwd=folder)`` or ``cli([...], cwd)``,
    returning ``returncode``, ``stdout`` and ``stderr`` (captured at the file
    descriptors). For the tests of what the command prints, refuses and leaves
    behind, not of its process (no signal, limit or environment of its own):
    saves a Python start, the imports and the kernels' cache load per call."""
    from types import SimpleNamespace

    from woodgen_cli.main import main

    def run(*args, cwd=None):
        if args and isinstance(args[0], (list, tuple)):  # cli([...], cwd)
            args, cwd = tuple(args[0]), args[1] if len(args) > 1 else cwd
        monkeypatch.chdir(cwd)
        capfd.readouterr()
        code = main(list(args))
        out, err = capfd.readouterr()
        return SimpleNamespace(returncode=code, stdout=out, stderr=err)

    return run
