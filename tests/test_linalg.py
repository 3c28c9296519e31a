"""The sparse Cholesky preconditioner: numeric refactorisation on a fixed pattern."""

import numpy as np
import pytest
import scipy.sparse as sp

from woodgen import _linalg as LA


@pytest.fixture(scope="module")
def matrices(small):
    """The stiffness matrix of the shared small lattice, and one on the same
    pattern with springs softened (creep) and 5 % more broken (explicit zeros)."""
    lat, solver, k1, _ = small
    rng = np.random.default_rng(0)
    k2 = k1 * rng.uniform(0.5, 1.0, lat.n_springs)
    k2[rng.random(lat.n_springs) < 0.05] = 0.0
    return solver.pattern.assemble_csr(k1, solver.reg), solver.pattern.assemble_csr(k2, solver.reg)


def test_factor_solves_and_refactor_equals_a_fresh_factor(matrices):
    a1, a2 = matrices
    b = np.random.default_rng(1).standard_normal(a1.shape[0])
    p = LA.CholeskyPreconditioner(a1)
    x1 = p @ b
    assert np.linalg.norm(a1 @ x1 - b) < 1e-8 * np.linalg.norm(b)
    p.refactor(a2)
    x2 = p @ b
    assert np.linalg.norm(a2 @ x2 - b) < 1e-8 * np.linalg.norm(b)
    fresh = LA.CholeskyPreconditioner(a2) @ b
    assert np.abs(x2 - fresh).max() <= 1e-10 * np.abs(fresh).max()
    # the same factorisation twice gives the same bits
    p.refactor(a2)
    assert np.array_equal(p @ b, x2)


def test_refactor_rejects_another_pattern(matrices):
    a1, _ = matrices
    p = LA.CholeskyPreconditioner(a1)
    other = (a1 + sp.eye(a1.shape[0], format="csr") + sp.eye(a1.shape[0], k=7, format="csr")
             + sp.eye(a1.shape[0], k=-7, format="csr")).tocsr()
    with pytest.raises(ValueError):
        p.refactor(other)


_BITS_SCRIPT = r"""
import hashlib, sys
import numpy as np
import woodgen
from woodgen import _cholmod, _linalg as LA
from woodgen.lattice import build_lattice
from woodgen.simulation import EquilibriumSolver
if sys.argv[1] == "kvxopt":
    _cholmod.available = lambda: False   # this process never loads the binding
lat = build_lattice(woodgen.load_species("hinoki"), 0.3, 3000, 2)
s = EquilibriumSolver(lat)
rng = np.random.default_rng(0)
k = lat.stiffness * rng.uniform(0.5, 1.0, lat.n_springs)
p = LA.CholeskyPreconditioner(s.pattern.assemble_csr(lat.stiffness, s.reg))
p.refactor(s.pattern.assemble_csr(k, s.reg))
assert p.binding == (sys.argv[1] == "ctypes")
print(hashlib.sha256((p @ rng.standard_normal(2 * lat.n_nodes)).tobytes()).hexdigest())
"""


def test_ctypes_binding_gives_kvxopts_factor_to_the_bit():
    """woodgen._cholmod calls the CHOLMOD kvxopt links, as kvxopt's module loaded
    it: each in a fresh process (so neither can borrow the other's loaded
    library), the refactorised factor's solve has the same bits. (Loaded on its
    own, the library's BLAS calls went to the ATLAS it names, and the bits
    differed.)"""
    import subprocess
    import sys

    from woodgen import _cholmod

    assert _cholmod.available(), _cholmod._lib_error
    out = [subprocess.run([sys.executable, "-c", _BITS_SCRIPT, mode], capture_output=True, text=True,
                          check=True).stdout.strip() for mode in ("ctypes", "kvxopt")]
    assert len(out[0]) == 64 and out[0] == out[1]


def test_ctypes_solves_run_concurrently_and_match(matrices):
    """Solves on one factor from several threads at once (each thread its own
    cholmod_common) give the single-threaded results to the bit."""
    import threading

    a1, _ = matrices
    p = LA.CholeskyPreconditioner(a1)
    assert p.binding
    rhs = np.random.default_rng(2).standard_normal((4, a1.shape[0]))
    want = [p @ r for r in rhs]
    got = [None] * 4

    def work(i):
        for _ in range(5):
            got[i] = p @ rhs[i]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(g.tobytes() == w.tobytes() for g, w in zip(got, want))
