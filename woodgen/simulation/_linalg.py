"""Sparse linear algebra shared by the equilibrium and moisture solvers: the
sparse Cholesky preconditioner, its fill-reducing ordering, and seeding pyamg's
random start vectors. Which preconditioner a lattice gets, and from what size
its factor is ordered by METIS, are the run's numerics
(:class:`woodgen.simulation.options.Numerics`)."""

from __future__ import annotations

import numpy as np

from .options import Numerics

_KVX_THREADS_SET = False


def _kvxopt_single_thread() -> None:
    """Pin the OpenBLAS bundled with kvxopt (CHOLMOD's dense kernels) to one
    thread, once: the supernodal factorisation's sums then have one order whatever
    the machine (byte-identical results on any number of workers), and two
    simulations on a 2-core machine do not fight over threads."""
    global _KVX_THREADS_SET
    if _KVX_THREADS_SET:
        return
    _KVX_THREADS_SET = True
    try:
        import ctypes
        import glob
        import os

        import kvxopt

        libdir = os.path.join(os.path.dirname(kvxopt.__file__), "..", "kvxopt.libs")
        for path in sorted(glob.glob(os.path.join(libdir, "*openblas*"))):
            fn = getattr(ctypes.CDLL(path), "openblas_set_num_threads", None)
            if fn is not None:
                fn(1)
    except Exception:  # pragma: no cover - a kvxopt build without bundled OpenBLAS
        pass


class SingleThreadBLAS:
    """Context manager: numpy's bundled OpenBLAS on one thread while simulating.

    The solver's BLAS calls are vector dot products and norms (10^4-10^6 long),
    where a second BLAS thread gains nothing and, on a loaded machine, spin-waits.
    One thread also keeps the reductions' order fixed. Best effort: a no-op when
    the library or its symbols are not found."""

    def __enter__(self):
        self._set = self._get = None
        self._old = None
        try:
            import ctypes
            import glob
            import os

            libdir = os.path.join(os.path.dirname(np.__file__), "..", "numpy.libs")
            for path in sorted(glob.glob(os.path.join(libdir, "*openblas*"))):
                lib = ctypes.CDLL(path)
                for suffix in ("64_", ""):
                    for stem in ("scipy_openblas", "openblas"):
                        get = getattr(lib, f"{stem}_get_num_threads{suffix}", None)
                        put = getattr(lib, f"{stem}_set_num_threads{suffix}", None)
                        if get is not None and put is not None:
                            self._get, self._set = get, put
                            break
                    if self._set:
                        break
                if self._set:
                    break
            if self._set:
                self._old = int(self._get())
                self._set(1)
        except Exception:  # pragma: no cover - platform without bundled OpenBLAS
            self._set = None
        return self

    def __exit__(self, *exc):
        if self._set and self._old:
            self._set(self._old)
        return False


class CholeskyPreconditioner:
    """``P @ r = K0^-1 r`` with K0 the matrix of the last (re)factorisation: a
    supernodal sparse Cholesky factor (CHOLMOD through kvxopt, its OpenBLAS on one
    thread). The symbolic analysis (fill-reducing ordering, supernodes) is done
    once for the fixed sparsity pattern of a lattice's matrices (broken springs
    stay as explicit zeros); :meth:`refactor` redoes only the numeric
    factorisation, about 10 solves' worth of work.

    Used as CG's preconditioner while the matrix drifts from K0: creep softens
    springs smoothly and breaks remove a few, so ``K0^-1 K`` stays close to the
    identity plus a low-rank term and CG needs a handful of iterations.

    The fill-reducing ordering is METIS's nested dissection (:func:`nested_dissection`)
    from ``metis_min_nodes`` nodes, CHOLMOD's AMD below (kvxopt's CHOLMOD is
    built without METIS). Given an ordering, CHOLMOD keeps it or its AMD, whichever
    gives the sparser factor. On the lattice's stiffness matrix nested dissection
    gives a sparser factor with larger supernodes (faster to factor and to apply;
    tested at 10,000 nodes).

    Parameters
    ----------
    a : scipy.sparse matrix, symmetric positive definite
    block : int
        Unknowns per node, numbered node by node (2 for the lattice's
        displacements, 1 for the moisture field): the ordering is computed on the
        node graph and keeps a node's unknowns together.
    metis_min_nodes : int
        Order by nested dissection from this many nodes (default:
        :attr:`Numerics.metis_min_nodes`).
    """

    dtype = np.dtype(np.float64)

    def __init__(self, a, block: int = 1, metis_min_nodes: int = Numerics.metis_min_nodes):
        from kvxopt import cholmod, matrix, spmatrix

        _kvxopt_single_thread()
        a = a.tocsr()
        a.sort_indices()
        n = a.shape[0]
        self.shape = a.shape
        self._indptr = a.indptr.copy()
        self._indices = a.indices.copy()
        rows = np.repeat(np.arange(n), np.diff(a.indptr))
        # the lower triangle in compressed columns is the upper part of each CSR
        # row (symmetry), in the same order
        self._upper = a.indices >= rows
        self._a = spmatrix(a.data[self._upper], a.indices[self._upper].astype(np.int64),
                           rows[self._upper].astype(np.int64), size=a.shape)
        if len(self._a.V) != int(self._upper.sum()):
            raise RuntimeError("CHOLMOD matrix lost entries")  # pragma: no cover
        cholmod.options["supernodal"] = 2
        cholmod.options["postorder"] = True
        if n // block >= metis_min_nodes:
            self.permutation = nested_dissection(a, block)
            self._f = cholmod.symbolic(self._a, p=matrix(self.permutation.tolist(), tc="i"))
        else:  # CHOLMOD's AMD
            self.permutation = None
            self._f = cholmod.symbolic(self._a)
        self.refactor(a)

    def refactor(self, a) -> None:
        """Numeric factorisation of ``a``, on the pattern given at construction."""
        from kvxopt import cholmod, matrix

        a = a.tocsr()
        if not a.has_sorted_indices:
            a.sort_indices()
        if not (np.array_equal(a.indptr, self._indptr) and np.array_equal(a.indices, self._indices)):
            raise ValueError("refactor needs the sparsity pattern of the first matrix")
        self._a.V = matrix(np.ascontiguousarray(a.data[self._upper], dtype=np.float64))
        cholmod.numeric(self._a, self._f)

    def matvec(self, r):
        from kvxopt import cholmod, matrix

        x = matrix(np.ascontiguousarray(r, dtype=np.float64))
        cholmod.solve(self._f, x)
        return np.array(x, dtype=np.float64).reshape(np.shape(r))

    __matmul__ = matvec


#: METIS's random seed: the ordering, and so every bit of the factor, is the same
#: from run to run and machine to machine (pymetis builds the METIS it bundles).
METIS_SEED = 20031


def nested_dissection(a, block: int = 1) -> np.ndarray:
    """Fill-reducing permutation of the unknowns of the symmetric matrix ``a``:
    METIS's multilevel nested dissection (METIS_NodeND, through pymetis) of its
    node graph, where node ``i`` owns unknowns ``block*i .. block*i + block-1``
    and two nodes are adjacent when any of their unknowns couple. Returns
    ``p`` with ``p[k]`` the unknown eliminated ``k``-th."""
    import pymetis
    import scipy.sparse as ssp

    n = a.shape[0]
    if n % block:
        raise ValueError(f"{n} unknowns are not whole nodes of {block}")
    m = n // block
    c = ssp.coo_matrix(a)
    i, j = c.row // block, c.col // block
    off = i != j
    g = ssp.csr_matrix((np.ones(int(off.sum()), dtype=np.int8), (i[off], j[off])), shape=(m, m))
    g = (g + g.T).tocsr()
    g.sort_indices()
    if g.nnz == 0:  # no couplings: any order is fill-free
        node_order = np.arange(m)
    else:
        opts = pymetis.Options(seed=METIS_SEED)
        adjacency = pymetis.CSRAdjacency(g.indptr.astype(np.int32), g.indices.astype(np.int32))
        node_order, _ = pymetis.nested_dissection(adjacency, options=opts)
        node_order = np.asarray(node_order, dtype=np.int64)
    return (block * node_order[:, None] + np.arange(block)[None, :]).ravel()


def seeded(fn, *args, **kwargs):
    """Call fn with numpy's global RNG seeded, restoring it after: pyamg's spectral
    radius estimates (Chebyshev smoother, prolongation smoothing) start from
    np.random.rand, which would make runs differ in the last bits."""
    state = np.random.get_state()
    np.random.seed(0x5EED)
    try:
        return fn(*args, **kwargs)
    finally:
        np.random.set_state(state)
