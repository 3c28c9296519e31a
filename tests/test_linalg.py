"""The sparse Cholesky preconditioner: numeric refactorisation on a fixed pattern."""

import numpy as np
import pytest
import scipy.sparse as sp

from woodgen.simulation import _linalg as LA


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


def test_nested_dissection_keeps_nodes_whole_and_repeats(matrices):
    a1, _ = matrices
    p = LA.nested_dissection(a1, block=2)
    n = a1.shape[0]
    assert np.array_equal(np.sort(p), np.arange(n))  # a permutation of the unknowns
    assert np.all(p[0::2] % 2 == 0) and np.array_equal(p[1::2], p[0::2] + 1)  # x, y together
    assert np.array_equal(LA.nested_dissection(a1, block=2), p)  # seeded: the same order
    with pytest.raises(ValueError):
        LA.nested_dissection(a1[:-1, :-1], block=2)


def test_nested_dissection_gives_a_sparser_factor_than_amd():
    """On a 10,000-node lattice METIS's ordering beats CHOLMOD's own AMD (fewer
    nonzeros in L), and the factor still solves exactly.
    (Below ``Numerics.metis_min_nodes`` the preconditioner uses AMD alone;
    lowered to 0 here.)"""
    import woodgen
    from kvxopt import cholmod
    from woodgen.simulation.lattice import build_lattice
    from woodgen.simulation.run import EquilibriumSolver

    lat = build_lattice(woodgen.load_species("hinoki"), 0.1, 10_000, 5)
    s = EquilibriumSolver(lat)
    a = s.pattern.assemble_csr(lat.stiffness, s.reg)
    p = LA.CholeskyPreconditioner(a, block=2, metis_min_nodes=0)
    assert p.permutation is not None
    b = np.random.default_rng(2).standard_normal(a.shape[0])
    assert np.linalg.norm(a @ (p @ b) - b) < 1e-8 * np.linalg.norm(b)
    nnz_nd = len(cholmod.getfactor(p._f).V)
    f_amd = cholmod.symbolic(p._a)  # no ordering given: CHOLMOD's AMD
    cholmod.numeric(p._a, f_amd)
    nnz_amd = len(cholmod.getfactor(f_amd).V)
    assert nnz_nd < 0.97 * nnz_amd


def test_small_matrices_keep_amd(matrices):
    a1, _ = matrices  # 2,000 nodes
    from woodgen.simulation.options import Numerics

    assert a1.shape[0] // 2 < Numerics().metis_min_nodes
    assert LA.CholeskyPreconditioner(a1, block=2).permutation is None
    # the threshold is the one given, not a module constant
    assert LA.CholeskyPreconditioner(a1, block=2, metis_min_nodes=1000).permutation is not None
