"""Fixtures shared by the solver tests, and runs several test modules read; how
the suite is spread over pytest-xdist's workers (``-n 2 --dist loadfile`` in
``pyproject.toml``)."""

from pathlib import Path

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


@pytest.fixture(scope="session")
def debarked_run_3000():
    """default_run_3000 debarked (``bark='off'``), for the expectations of the bare
    side's drying and checking, which the default log's bark slows and delays
    (test_simulation's moist_run_debarked, test_cracks' run_debarked). Do not modify it."""
    from woodgen.spec import Spec

    return woodgen.simulate(Spec(nodes=3000, sections=12, years=5, seed=1, bark="off"))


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


# --- pytest-xdist: which worker runs what ------------------------------------
#
# ``--dist loadfile`` keeps a test file on one worker, so its module fixtures
# are made once. Files sharing a session fixture form one unit (below), and the
# units go out longest first (the rest in collection order), so the last unit
# handed out is a short one and neither worker idles at the end.

#: Files that share a session fixture (``default_run_3000``): one worker runs both.
SAME_WORKER = {"test_cracks.py": "test_simulation.py"}

#: The longest units (summed test durations on 2 cores, under ``-n 2``), longest
#: first; a file not named here follows them, in collection order. A hint for the
#: order only: a wrong or missing entry costs wall time, never a test.
LONGEST_FIRST = [
    "test_endcap_quality.py", "test_blender_addon.py", "test_farm_batch.py", "test_simulation.py",
    "test_farm_faults.py",
    "test_generate.py", "test_bake_shared.py", "test_softening.py", "test_production_sweep.py",
    "test_textures.py", "test_usd_e2e.py", "test_render.py", "test_faults_generate.py",
]


def _unit(nodeid: str) -> str:
    name = Path(nodeid.split("::", 1)[0]).name
    return SAME_WORKER.get(name, name)


def pytest_configure_node(node):
    """The controller tells each worker its ``--dist`` mode (a worker's own
    ``dist`` option is always ``no``)."""
    node.workerinput["woodgen_dist"] = node.config.getoption("dist")


def pytest_collection_modifyitems(config, items):
    """On an xdist worker under ``--dist loadfile``: the collection in
    :data:`LONGEST_FIRST` order (the controller hands out the units in the order
    the workers collected them; every worker sorts the same)."""
    if getattr(config, "workerinput", {}).get("woodgen_dist") == "loadfile":
        rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
        items.sort(key=lambda item: rank.get(_unit(item.nodeid), len(rank)))


def pytest_xdist_make_scheduler(config, log):
    """``--dist loadfile`` with the :data:`SAME_WORKER` files in one unit, the
    units in collection order; other ``--dist`` modes are xdist's own."""
    if config.getoption("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class Scheduling(LoadFileScheduling):
        def _split_scope(self, nodeid):
            return _unit(nodeid)

    config.option.loadscopereorder = False  # the workers' order, not xdist's by test count
    return Scheduling(config, log)


# --- the numba kernels, compiled once before the workers start --------------
#
# A fresh install has no compiled kernels (~50 s CPU: simulation ~30, mesh and
# appearance ~22). Two workers starting on an empty cache would each compile
# the kernels they meet first. When the cache holds none, the controller has
# them compiled first, by two processes at once: a small simulation, and a small
# generate whose simulation is the synthetic one (mesh and appearance kernels),
# so each kernel is compiled by one process. numba writes its cache files under
# a temporary name and renames them into place, so a kernel the workers still
# compile (a signature only a test uses) is safe to compile twice.

WARM_SIMULATION = """
import woodgen
woodgen.simulate(woodgen.Spec(nodes=2000, sections=2, years=1.0, seed=1))
"""

WARM_MESH_AND_LOOK = """
import sys
import woodgen
import woodgen.simulation.run as run
from synthetic_simulation import synthetic_result

run.simulate = lambda spec, **kw: synthetic_result(spec)
folder = sys.argv[1]
for topology in ("stable", "varying"):
    woodgen.generate(woodgen.Spec(nodes=2000, sections=2, years=1.0, seed=1, texture_size=64,
                                  topology=topology),
                     [f"{folder}/{topology}.usdc", f"{folder}/{topology}.glb"])
"""


def _kernels_cached() -> bool:
    """Whether numba's cache already holds a simulation kernel and an appearance
    kernel (in the package's ``__pycache__`` folders, ``$NUMBA_CACHE_DIR`` or the
    user-wide cache folder). Stale entries count: the workers recompile those."""
    import os

    pkg = Path(woodgen.__file__).resolve().parent
    roots = [pkg / sub / "__pycache__" for sub in ("simulation", "appearance")]
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path("~/.cache").expanduser()) / "numba"
    roots += [Path(p) for p in (os.environ.get("NUMBA_CACHE_DIR"), user) if p]
    return all(any(next(root.rglob(f"{name}.*.nbi"), None) for root in roots if root.is_dir())
               for name in ("_solver_kernels", "_texture_kernels"))


@pytest.hookimpl(tryfirst=True)  # before xdist's own sessionstart starts the workers
def pytest_sessionstart(session):
    config = session.config
    if hasattr(config, "workerinput") or (config.getoption("numprocesses", None) or 0) < 2:
        return
    if _kernels_cached():
        return
    import os
    import subprocess
    import sys
    import tempfile

    here = str(Path(__file__).resolve().parent)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [here, os.environ.get("PYTHONPATH")]))}
    with tempfile.TemporaryDirectory(prefix="woodgen-warm-") as folder:
        procs = [subprocess.Popen([sys.executable, "-c", code, folder], cwd=folder, env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for code in (WARM_SIMULATION, WARM_MESH_AND_LOOK)]
        for proc in procs:
            # a failure here is left to the tests to find and report
            try:
                proc.wait(timeout=900)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
