"""Numerical kernels of the simulation: spring kinematics, nodal forces, the
plain explicit relaxation (the thesis's eqs. 4.4-4.5) and sparse assembly.

Every numba kernel here is small and has a plain numpy twin (same name with a
``_np`` suffix) that the tests compare it against. Kernels are serial loops
(``cache=True``, no ``parallel``): a parallel reduction would make the summation
order, and so the last bits of the result, depend on the thread count.

Conventions (see :mod:`woodgen.simulation`): ``u`` is the (N, 2) nodal
displacement from the green positions, m; ``n`` the (M, 2) unit rest direction
of each spring (node 0 to node 1); ``ext = n . (u_1 - u_0)`` the spring's
linearised elongation, m; ``g`` the spring's free elongation (shrinkage and
creep), m; ``k`` the spring constant per metre of log, N/m per m (0 for a broken
spring). A spring's tension is ``k (ext - g)`` (N per m of log).
"""

from __future__ import annotations

import numpy as np
import numba as nb
import scipy.sparse as sp


# --- kinematics and forces -------------------------------------------------

@nb.njit(cache=True)
def spring_extension(u, springs, n):
    """Linearised elongation of every spring, ``n . (u[j] - u[i])``.

    Parameters
    ----------
    u : (N, 2) float64, m
    springs : (M, 2) int32
    n : (M, 2) float64, unit rest directions

    Returns
    -------
    (M,) float64, m
    """
    m = springs.shape[0]
    out = np.empty(m)
    for s in range(m):
        i = springs[s, 0]
        j = springs[s, 1]
        out[s] = n[s, 0] * (u[j, 0] - u[i, 0]) + n[s, 1] * (u[j, 1] - u[i, 1])
    return out


@nb.njit(cache=True)
def max_norm(v):
    """Largest Euclidean norm of the rows of ``v`` (N, 2): ``sqrt(max(x^2 + y^2))``,
    which equals the max of the rows' norms to the bit (the square root is
    correctly rounded and monotone). One pass, no temporaries (numpy's
    ``sqrt((v * v).sum(axis=1)).max()`` took 0.76 ms at 100,000 rows, this 0.04)."""
    best = 0.0
    for i in range(v.shape[0]):
        q = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1]
        if q > best:
            best = q
        elif q != q:
            return np.nan  # as numpy's max: a NaN row is never "below tolerance"
    return np.sqrt(best)


def max_norm_np(v):
    """numpy twin of :func:`max_norm`."""
    return float(np.sqrt((v * v).sum(axis=1)).max())


def spring_extension_np(u, springs, n):
    """numpy twin of :func:`spring_extension`."""
    d = u[springs[:, 1]] - u[springs[:, 0]]
    return (d * n).sum(axis=1)


@nb.njit(cache=True)
def nodal_forces(u, springs, n, k, g):
    """Net spring force on every node (eq. 4.4, linearised), N per m of log.

    A spring in tension ``t = k (ext - g) > 0`` pulls node i towards j
    (``+t n`` on i) and j towards i (``-t n`` on j).

    Returns
    -------
    (N, 2) float64
    """
    f = np.zeros_like(u)
    for s in range(springs.shape[0]):
        i = springs[s, 0]
        j = springs[s, 1]
        ext = n[s, 0] * (u[j, 0] - u[i, 0]) + n[s, 1] * (u[j, 1] - u[i, 1])
        t = k[s] * (ext - g[s])
        f[i, 0] += t * n[s, 0]
        f[i, 1] += t * n[s, 1]
        f[j, 0] -= t * n[s, 0]
        f[j, 1] -= t * n[s, 1]
    return f


@nb.njit(cache=True)
def nodal_imbalance(u, springs, n, k, g, reg):
    """``nodal_forces(u, springs, n, k, g) - reg * u`` in one call, with no
    temporaries (the same operations on every element, so the same bits): the net
    force of the springs and of the weak grounding springs ``reg``, (N, 2)."""
    f = nodal_forces(u, springs, n, k, g)
    for i in range(f.shape[0]):
        f[i, 0] -= reg * u[i, 0]
        f[i, 1] -= reg * u[i, 1]
    return f


@nb.njit(cache=True)
def recycle_update(aw, gram, w, changed, dk, springs, n):
    """Rank-one updates of the recycled images ``aw = K w`` (m, 2N) and their Gram
    matrix ``gram = w aw^T`` (m, m), in place, for springs ``changed`` whose
    constants moved by ``dk``: ``aw += dk_s b_s (b_s . w)`` per spring, ``b_s`` its
    unit elongation vector, and ``gram += e t^T`` with ``e`` (m, c) each
    direction's elongation of each changed spring (``b_s . w``) and ``t = e dk``.
    The four scatters run in the order of :func:`recycle_update_np`'s
    ``np.add.at`` (the second ends' x, their y, the first ends' x, their y), so
    ``aw`` is the same to the bit; the Gram sums run in spring order (BLAS may
    sum in another order: the same to rounding, tested)."""
    m = w.shape[0]
    c = changed.shape[0]
    e = np.empty((m, c))
    t = np.empty((m, c))
    for a in range(m):
        for q in range(c):
            s = changed[q]
            i2 = 2 * springs[s, 0]
            j2 = 2 * springs[s, 1]
            e[a, q] = n[s, 0] * (w[a, j2] - w[a, i2]) + n[s, 1] * (w[a, j2 + 1] - w[a, i2 + 1])
            t[a, q] = e[a, q] * dk[q]
    for a in range(m):
        for q in range(c):
            aw[a, 2 * springs[changed[q], 1]] += t[a, q] * n[changed[q], 0]
        for q in range(c):
            aw[a, 2 * springs[changed[q], 1] + 1] += t[a, q] * n[changed[q], 1]
        for q in range(c):
            aw[a, 2 * springs[changed[q], 0]] += -t[a, q] * n[changed[q], 0]
        for q in range(c):
            aw[a, 2 * springs[changed[q], 0] + 1] += -t[a, q] * n[changed[q], 1]
    for a in range(m):
        for b in range(m):
            acc = 0.0
            for q in range(c):
                acc += e[a, q] * t[b, q]
            gram[a, b] += acc


def recycle_update_np(aw, gram, w, changed, dk, springs, n):
    """numpy twin of :func:`recycle_update` (``np.add.at``, BLAS)."""
    i2 = 2 * springs[changed, 0].astype(np.int64)
    j2 = 2 * springs[changed, 1].astype(np.int64)
    nx, ny = n[changed, 0], n[changed, 1]
    e = nx * (w[:, j2] - w[:, i2]) + ny * (w[:, j2 + 1] - w[:, i2 + 1])
    t = e * dk
    np.add.at(aw, (slice(None), j2), t * nx)
    np.add.at(aw, (slice(None), j2 + 1), t * ny)
    np.add.at(aw, (slice(None), i2), -t * nx)
    np.add.at(aw, (slice(None), i2 + 1), -t * ny)
    gram += e @ t.T


@nb.njit(cache=True)
def changed_indices(a, b):
    """Sorted indices where ``a != b`` (``np.flatnonzero(a != b)`` without the mask)."""
    k = 0
    for i in range(a.shape[0]):
        if a[i] != b[i]:
            k += 1
    out = np.empty(k, dtype=np.int64)
    k = 0
    for i in range(a.shape[0]):
        if a[i] != b[i]:
            out[k] = i
            k += 1
    return out


def nodal_forces_np(u, springs, n, k, g):
    """numpy twin of :func:`nodal_forces` (bincount sums in spring order)."""
    t = k * (spring_extension_np(u, springs, n) - g)
    nn = len(u)
    f = np.empty_like(u)
    for c in range(2):
        tc = t * n[:, c]
        f[:, c] = np.bincount(springs[:, 0], weights=tc, minlength=nn) - \
            np.bincount(springs[:, 1], weights=tc, minlength=nn)
    return f


@nb.njit(cache=True)
def node_stiffness(springs, n_nodes, k):
    """Diagonal stiffness per node (sum of the springs' constants), N/m per m.
    Used as the lumped "mass" of the explicit relaxation."""
    d = np.zeros(n_nodes)
    for s in range(springs.shape[0]):
        d[springs[s, 0]] += k[s]
        d[springs[s, 1]] += k[s]
    return d


def node_stiffness_np(springs, n_nodes, k):
    """numpy twin of :func:`node_stiffness`."""
    return np.bincount(springs[:, 0], weights=k, minlength=n_nodes) + \
        np.bincount(springs[:, 1], weights=k, minlength=n_nodes)


# --- explicit relaxation (reference solver) ---------------------------------

@nb.njit(cache=True)
def relax_explicit(u0, springs, n, k, g, f_tol, max_iter, damping, ground=0.0):
    """The thesis's explicit relaxation: move every node along its net force in
    short steps until every nodal force is below ``f_tol`` (eq. 4.5).

    Damped dynamic relaxation: each node has a fictitious mass equal to its
    diagonal stiffness (so a unit time step is stable), velocity
    ``v <- damping * v + F / m`` and ``u <- u + v``. It needs O(L) steps for a
    lattice L springs across, which is why the simulation uses a sparse solver;
    this is kept as the plain reference the tests compare the fast solver with.

    Parameters
    ----------
    u0 : (N, 2) float64
        Start displacement, m.
    springs, n, k, g : see the module docstring.
    f_tol : float
        Force tolerance, N per m of log (max over nodes of |F|).
    max_iter : int
    damping : float
        Velocity retention per step, 0 < damping < 1 (about 1 - 2/L is optimal).
    ground : float
        Stiffness of a weak spring from every node to its green position, N/m per m
        (the fast solver's regularisation, so both solve the same equations).

    Returns
    -------
    u : (N, 2) float64
    iterations : int
    max_force : float
        max |F| reached, N per m.
    """
    nn = u0.shape[0]
    u = u0.copy()
    v = np.zeros_like(u)
    mass = node_stiffness(springs, nn, k)
    for a in range(nn):
        mass[a] += ground
        if mass[a] <= 0.0:
            mass[a] = 1.0  # a node with no intact spring feels no force
    # Stability: the largest eigenvalue of M^-1 K is <= 2 for this lumped mass
    # (Gershgorin), so a half step (0.5 F / m) keeps the damped iteration stable.
    fmax = 0.0
    it = 0
    for it in range(max_iter):
        f = nodal_forces(u, springs, n, k, g)
        if ground != 0.0:
            f -= ground * u
        fmax = 0.0
        for a in range(nn):
            fa = np.sqrt(f[a, 0] ** 2 + f[a, 1] ** 2)
            if fa > fmax:
                fmax = fa
        if fmax < f_tol:
            break
        for a in range(nn):
            v[a, 0] = damping * v[a, 0] + 0.5 * f[a, 0] / mass[a]
            v[a, 1] = damping * v[a, 1] + 0.5 * f[a, 1] / mass[a]
            u[a, 0] += v[a, 0]
            u[a, 1] += v[a, 1]
    return u, it, fmax


def relax_explicit_np(u0, springs, n, k, g, f_tol, max_iter, damping, ground=0.0):
    """numpy twin of :func:`relax_explicit` (same iteration, vectorised)."""
    u = u0.copy()
    v = np.zeros_like(u)
    mass = node_stiffness_np(springs, len(u), k) + ground
    mass[mass <= 0] = 1.0
    fmax = 0.0
    it = 0
    for it in range(max_iter):
        f = nodal_forces_np(u, springs, n, k, g) - ground * u
        fmax = float(np.sqrt((f * f).sum(axis=1)).max())
        if fmax < f_tol:
            break
        v = damping * v + 0.5 * f / mass[:, None]
        u = u + v
    return u, it, fmax


# --- sparse assembly --------------------------------------------------------

def graph_csr_pattern(springs: np.ndarray, n_nodes: int):
    """CSR sparsity of the node graph (every spring both ways plus the diagonal).

    Returns ``(indices, indptr, pos_ij, pos_ji, pos_diag)``: the CSR index arrays
    (int32) and, for each spring and each node, where its (i, j), (j, i) and (i, i)
    entries sit in the data array, so a matrix on this pattern is filled by
    writing straight into its data array.
    """
    m = len(springs)
    i, j = springs[:, 0].astype(np.int64), springs[:, 1].astype(np.int64)
    diag = np.arange(n_nodes, dtype=np.int64)
    rows = np.concatenate([i, j, diag])
    cols = np.concatenate([j, i, diag])
    order = np.lexsort((cols, rows))
    where = np.empty_like(order)
    where[order] = np.arange(len(order))
    indices = cols[order].astype(np.int32)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n_nodes))]).astype(np.int32)
    return indices, indptr, where[:m], where[m:2 * m], where[2 * m:]


class StiffnessPattern:
    """Fixed sparsity pattern of the (2N x 2N) stiffness matrix of a lattice,
    in 2x2 block (BSR) form, so re-assembly after breaks is a few vector ops.

    Block (i, j) of a spring s = (i, j) is ``-k_s n n^T``; the diagonal block
    (i, i) sums ``k_s n n^T`` over the springs at i.

    Parameters
    ----------
    springs : (M, 2) int32
    n : (M, 2) float64
    n_nodes : int
    """

    def __init__(self, springs: np.ndarray, n: np.ndarray, n_nodes: int):
        self.n_nodes = n_nodes
        self.indices, self.indptr, self.pos_ij, self.pos_ji, self.pos_diag = \
            graph_csr_pattern(springs, n_nodes)
        # n n^T per spring, flattened (M, 4): xx, xy, yx, yy.
        self.nn = np.stack([n[:, 0] * n[:, 0], n[:, 0] * n[:, 1],
                            n[:, 1] * n[:, 0], n[:, 1] * n[:, 1]], axis=1)
        self.springs = springs
        # scalar CSR of the same matrix: entry (q, r) of block e (row a, p-th
        # block of the row, L blocks in it) sits at 4 ptr[a] + q 2L + 2p + r
        ptr = self.indptr.astype(np.int64)
        rows = np.repeat(np.arange(n_nodes), np.diff(ptr))
        lens = np.diff(ptr)[rows]
        self.csr_base = 4 * ptr[rows] + 2 * (np.arange(len(self.indices)) - ptr[rows])
        self.csr_rowlen = 2 * lens
        sptr = np.empty(2 * n_nodes + 1, dtype=np.int64)
        sptr[0:-1:2] = 4 * ptr[:-1]
        sptr[1::2] = 4 * ptr[:-1] + 2 * np.diff(ptr)
        sptr[-1] = 4 * ptr[-1]
        sidx = np.empty(4 * len(self.indices), dtype=np.int32)
        col = self.indices.astype(np.int64)
        for q in range(2):
            for r in range(2):
                sidx[self.csr_base + q * self.csr_rowlen + r] = 2 * col + r
        self.csr_indptr = sptr.astype(np.int32)
        self.csr_indices = sidx

    def assemble_csr(self, k: np.ndarray, reg: float = 0.0) -> sp.csr_matrix:
        """The matrix of :meth:`assemble` as scalar CSR, written straight into its
        data array (bit for bit ``assemble(k, reg).tocsr()``)."""
        data = _assemble_csr(k, self.springs, self.nn, self.pos_ij, self.pos_ji, self.pos_diag,
                             self.csr_base, self.csr_rowlen, float(reg), self.n_nodes)
        nd = 2 * self.n_nodes
        a = sp.csr_matrix((data, self.csr_indices, self.csr_indptr), shape=(nd, nd))
        a.has_sorted_indices = True
        return a

    def assemble(self, k: np.ndarray, reg: float = 0.0) -> sp.bsr_matrix:
        """BSR stiffness matrix for spring constants ``k`` (0 = broken), plus
        ``reg`` on the diagonal (N/m per m)."""
        blk = k[:, None] * self.nn  # (M, 4)
        data = np.zeros((len(self.indices), 4))
        data[self.pos_ij] = -blk
        data[self.pos_ji] = -blk
        d = np.empty((self.n_nodes, 4))
        for c in range(4):
            d[:, c] = np.bincount(self.springs[:, 0], weights=blk[:, c], minlength=self.n_nodes) + \
                np.bincount(self.springs[:, 1], weights=blk[:, c], minlength=self.n_nodes)
        d[:, 0] += reg
        d[:, 3] += reg
        data[self.pos_diag] = d
        nb2 = self.n_nodes
        return sp.bsr_matrix((data.reshape(-1, 2, 2), self.indices, self.indptr),
                             shape=(2 * nb2, 2 * nb2))


@nb.njit(cache=True)
def _assemble_csr(k, springs, nn, pos_ij, pos_ji, pos_diag, base, rowlen, reg, n_nodes):
    data = np.zeros(4 * len(base))
    m = springs.shape[0]
    d0 = np.zeros((n_nodes, 4))
    d1 = np.zeros((n_nodes, 4))
    for s in range(m):
        for c in range(4):
            b = k[s] * nn[s, c]
            q, r = c // 2, c % 2
            e = pos_ij[s]
            data[base[e] + q * rowlen[e] + r] = -b
            e = pos_ji[s]
            data[base[e] + q * rowlen[e] + r] = -b
            d0[springs[s, 0], c] += b
            d1[springs[s, 1], c] += b
    for a in range(n_nodes):
        e = pos_diag[a]
        for c in range(4):
            v = d0[a, c] + d1[a, c]
            if c == 0 or c == 3:
                v += reg
            q, r = c // 2, c % 2
            data[base[e] + q * rowlen[e] + r] = v
    return data


def load_vector(springs: np.ndarray, n: np.ndarray, k: np.ndarray, g: np.ndarray,
                n_nodes: int) -> np.ndarray:
    """Right-hand side ``B^T (k g)`` of ``K u = B^T k g``, (2N,) float64, N per m.

    Equilibrium of the linearised springs: tension ``k (B u - g) `` summed at the
    nodes is zero, so ``B^T k B u = B^T k g``."""
    # The net force at u = 0 is exactly B^T k g (F(u) = B^T k g - K u).
    return _load_vector(springs, n, k, g, n_nodes).ravel()


@nb.njit(cache=True)
def _load_vector(springs, n, k, g, n_nodes):
    # the same sums in the same order as nodal_forces_np at u = 0 (the node-0
    # and node-1 sums apart, then their difference), so the bits agree
    f0 = np.zeros((n_nodes, 2))
    f1 = np.zeros((n_nodes, 2))
    for s in range(springs.shape[0]):
        t = k[s] * (0.0 - g[s])
        for c in range(2):
            f0[springs[s, 0], c] += t * n[s, c]
            f1[springs[s, 1], c] += t * n[s, c]
    return f0 - f1


def load_vector_np(springs, n, k, g, n_nodes):
    """numpy twin of :func:`load_vector`."""
    return nodal_forces_np(np.zeros((n_nodes, 2)), springs, n, k, g).ravel()


# --- local relaxation after a break (the fast solver's event update) --------

def node_spring_index(springs: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR incidence node -> springs: ``ptr`` (N+1,), ``spr`` (2M,) spring indices,
    ``nbr`` (2M,) the spring's other node."""
    m = len(springs)
    nodes = np.concatenate([springs[:, 0], springs[:, 1]]).astype(np.int64)
    spr = np.concatenate([np.arange(m), np.arange(m)]).astype(np.int64)
    other = np.concatenate([springs[:, 1], springs[:, 0]]).astype(np.int64)
    order = np.lexsort((spr, nodes))
    ptr = np.concatenate([[0], np.cumsum(np.bincount(nodes, minlength=n_nodes))]).astype(np.int64)
    return ptr, spr[order], other[order]


@nb.njit(cache=True)
def patch_nodes(seeds, ptr, nbr, depth, mark, stamp):
    """Nodes within ``depth`` lattice hops of the ``seeds`` (breadth-first, in
    visiting order). ``mark`` (N,) int64 work array; nodes with
    ``mark == stamp`` count as visited (pass a new stamp per call)."""
    out = np.empty(len(mark), dtype=np.int64)
    cnt = 0
    for s in seeds:
        if mark[s] != stamp:
            mark[s] = stamp
            out[cnt] = s
            cnt += 1
    start = 0
    for _ in range(depth):
        end = cnt
        for q in range(start, end):
            a = out[q]
            for e in range(ptr[a], ptr[a + 1]):
                b = nbr[e]
                if mark[b] != stamp:
                    mark[b] = stamp
                    out[cnt] = b
                    cnt += 1
        start = end
    return out[:cnt].copy()


@nb.njit(cache=True)
def relax_patch_pair(u, v, patch, ptr, spr, springs, n, k, g, gl, lam, gv, glv, lamv, ground, sweeps,
                     fn, fu, fv):
    """Symmetric block Gauss-Seidel sweeps over the ``patch`` nodes, in place, of two
    fields at once: each node moves to the position where its net force (springs
    + grounding) vanishes with its neighbours held, in ``u`` for free elongations
    ``g + lam gl`` and in ``v`` for ``gv + lamv glv``, with nodal loads ``fu fn``
    and ``fv fn`` beside the springs' (``fn`` (N, 2): the ramp's start imbalance,
    :mod:`woodgen.simulation`): the simulation's state and its response to the
    load increment, updated locally after a break. The fields
    do not interact, so each equals a pass of its own (tested against the numpy
    twin).

    What does not change from sweep to sweep is gathered once, in the patch's
    order: each node's intact springs (ends, constant, direction, the direction
    signed towards the node, both free elongations) and its 2x2 stiffness. The
    sweeps then read short contiguous arrays (1.5x faster than re-reading the
    lattice's arrays every sweep, measured at 50,000 nodes: 0.25 vs 0.38 ms for a
    440-node patch); the arithmetic, and so every bit, is the same."""
    npch = len(patch)
    cnt = 0
    for q in range(npch):
        a = patch[q]
        for e in range(ptr[a], ptr[a + 1]):
            if k[spr[e]] != 0.0:
                cnt += 1
    off = np.empty(npch + 1, dtype=np.int64)
    ei = np.empty(cnt, dtype=np.int64)
    ej = np.empty(cnt, dtype=np.int64)
    ek = np.empty(cnt)
    ex = np.empty(cnt)
    ey = np.empty(cnt)
    sx = np.empty(cnt)  # the direction with the sign of the force on the node
    sy = np.empty(cnt)
    cu = np.empty(cnt)
    cv = np.empty(cnt)
    bxx = np.empty(npch)
    bxy = np.empty(npch)
    byy = np.empty(npch)
    bdet = np.empty(npch)
    c = 0
    off[0] = 0
    for q in range(npch):
        a = patch[q]
        kxx = ground
        kxy = 0.0
        kyy = ground
        for e in range(ptr[a], ptr[a + 1]):
            s = spr[e]
            ks = k[s]
            if ks == 0.0:
                continue
            nx = n[s, 0]
            ny = n[s, 1]
            ei[c] = springs[s, 0]
            ej[c] = springs[s, 1]
            ek[c] = ks
            ex[c] = nx
            ey[c] = ny
            # the spring pulls its first node along n and its second against it
            sx[c] = nx if a == springs[s, 0] else -nx
            sy[c] = ny if a == springs[s, 0] else -ny
            cu[c] = g[s] + lam * gl[s]
            cv[c] = gv[s] + lamv * glv[s]
            kxx += ks * nx * nx
            kxy += ks * nx * ny
            kyy += ks * ny * ny
            c += 1
        off[q + 1] = c
        bxx[q] = kxx
        bxy[q] = kxy
        byy[q] = kyy
        bdet[q] = kxx * kyy - kxy * kxy
    for sw in range(2 * sweeps):
        for r in range(npch):
            q = r if sw % 2 == 0 else npch - 1 - r
            det = bdet[q]
            if det <= 0.0:
                continue
            a = patch[q]
            fx = fu * fn[a, 0] - ground * u[a, 0]
            fy = fu * fn[a, 1] - ground * u[a, 1]
            hx = fv * fn[a, 0] - ground * v[a, 0]
            hy = fv * fn[a, 1] - ground * v[a, 1]
            for e in range(off[q], off[q + 1]):
                i = ei[e]
                j = ej[e]
                ks = ek[e]
                nx = ex[e]
                ny = ey[e]
                t = ks * (nx * (u[j, 0] - u[i, 0]) + ny * (u[j, 1] - u[i, 1]) - cu[e])
                w = ks * (nx * (v[j, 0] - v[i, 0]) + ny * (v[j, 1] - v[i, 1]) - cv[e])
                fx += t * sx[e]
                fy += t * sy[e]
                hx += w * sx[e]
                hy += w * sy[e]
            kxx = bxx[q]
            kxy = bxy[q]
            kyy = byy[q]
            u[a, 0] += (kyy * fx - kxy * fy) / det
            u[a, 1] += (kxx * fy - kxy * fx) / det
            v[a, 0] += (kyy * hx - kxy * hy) / det
            v[a, 1] += (kxx * hy - kxy * hx) / det


def relax_patch_np(u, patch, ptr, spr, springs, n, k, g, gl, lam, ground, sweeps, fn=None, fs=0.0):
    """numpy twin of one field of :func:`relax_patch_pair` (same sweep order,
    per-node numpy)."""
    g = g + lam * gl
    npch = len(patch)
    for sw in range(2 * sweeps):
        order = patch if sw % 2 == 0 else patch[::-1]
        for a in order:
            e = spr[ptr[a]:ptr[a + 1]]
            e = e[k[e] != 0.0]
            i, j = springs[e, 0], springs[e, 1]
            ne = n[e]
            t = k[e] * ((ne * (u[j] - u[i])).sum(axis=1) - g[e])
            sign = np.where(i == a, 1.0, -1.0)
            f = (sign * t) @ ne - ground * u[a]
            if fn is not None:
                f = f + fs * fn[a]
            kk = (k[e][:, None, None] * ne[:, :, None] * ne[:, None, :]).sum(axis=0) + ground * np.eye(2)
            if np.linalg.det(kk) <= 0.0:
                continue
            u[a] += np.linalg.solve(kk, f)
    return u


# --- crack grouping: breadth-first trees of the cracks ----------------------

@nb.njit(cache=True)
def bfs_forest(indptr, indices, sources):
    """Breadth-first trees of a graph's components, one from each source (one
    source per component): neighbours are visited in CSR order, like
    ``scipy.sparse.csgraph.breadth_first_order``. Returns ``order`` (visiting
    order, component after component), ``pred`` (-1 at the roots and unvisited
    nodes), ``dist`` (hops from the root) and ``offsets`` (component c is
    ``order[offsets[c]:offsets[c + 1]]``)."""
    nv = len(indptr) - 1
    order = np.empty(nv, dtype=np.int64)
    pred = np.full(nv, -1, dtype=np.int64)
    dist = np.zeros(nv, dtype=np.int64)
    seen = np.zeros(nv, dtype=np.bool_)
    offsets = np.empty(len(sources) + 1, dtype=np.int64)
    cnt = 0
    for c in range(len(sources)):
        offsets[c] = cnt
        s = sources[c]
        seen[s] = True
        order[cnt] = s
        cnt += 1
        head = offsets[c]
        while head < cnt:
            a = order[head]
            head += 1
            for e in range(indptr[a], indptr[a + 1]):
                b = indices[e]
                if not seen[b]:
                    seen[b] = True
                    pred[b] = a
                    dist[b] = dist[a] + 1
                    order[cnt] = b
                    cnt += 1
    offsets[len(sources)] = cnt
    return order[:cnt].copy(), pred, dist, offsets


def bfs_forest_np(indptr, indices, sources):
    """Twin of :func:`bfs_forest` built on scipy's breadth_first_order."""
    from scipy.sparse import csgraph

    nv = len(indptr) - 1
    g = sp.csr_matrix((np.ones(len(indices)), indices, indptr), shape=(nv, nv))
    pred = np.full(nv, -1, dtype=np.int64)
    dist = np.zeros(nv, dtype=np.int64)
    parts, offsets = [], [0]
    for s in sources:
        bfs, pr = csgraph.breadth_first_order(g, int(s), directed=True, return_predecessors=True)
        for v in bfs[1:]:
            pred[v] = pr[v]
            dist[v] = dist[pr[v]] + 1
        parts.append(bfs)
        offsets.append(offsets[-1] + len(bfs))
    order = np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, dtype=np.int64)
    return order, pred, dist, np.array(offsets, dtype=np.int64)


# --- the break-event search of the load ramp --------------------------------

# The event queue: candidate q is spring cand[q] with cached ratio cf[0, q] at load
# level cf[2, q], rate cf[1, q] per unit load, and the level cf[3, q] at which it
# reaches its limit (inf if it does not rise, or is broken). ``tree`` is a min
# segment tree over cf[3] (leaves at P + q, P = len(tree) // 2), so the next
# event is found in O(log) instead of a scan of every candidate; ``rbuf[:n_r]``
# holds the candidates refreshed since the last search (the only ones that can be
# over their limit at the current level: the others were below it and advance
# along their rates).

def event_queue(m: int):
    """Empty event-queue arrays for up to ``m`` candidates: ``(slot, cand, cf, tree,
    rbuf)`` (see the comment above :func:`event_queue`)."""
    p = 1
    while p < max(m, 1):
        p *= 2
    # rbuf: a search's kept candidates plus, between two searches, the refreshes
    # of one local update (a spring is refreshed from each of its two nodes)
    return (np.full(m, -1, dtype=np.int64), np.empty(m, dtype=np.int64), np.empty((4, m)),
            np.full(2 * p, np.inf), np.empty(3 * m + 1, dtype=np.int64))


@nb.njit(cache=True, inline="always")
def _tree_set(tree, q, v):
    i = len(tree) // 2 + q
    tree[i] = v
    i >>= 1
    while i >= 1:
        a = tree[2 * i]
        b = tree[2 * i + 1]
        tree[i] = a if a < b else b
        i >>= 1


@nb.njit(cache=True)
def _tree_collect(tree, lim, out, count_only):
    """Leaves (candidate positions) with value <= lim: their number, and written to
    ``out`` unless ``count_only``."""
    p = len(tree) // 2
    stack = np.empty(128, dtype=np.int64)  # holds at most one sibling per level
    stack[0] = 1
    top = 1
    cnt = 0
    while top > 0:
        top -= 1
        i = stack[top]
        if tree[i] > lim:
            continue
        if i >= p:
            if not count_only:
                out[cnt] = i - p
            cnt += 1
        else:
            stack[top] = 2 * i + 1
            stack[top + 1] = 2 * i
            top += 2
    return cnt


@nb.njit(cache=True, inline="always")
def _level(r, d, lam):
    """Load level at which a ratio r at level lam, rising by d per unit load,
    reaches 1 (inf if it does not rise)."""
    return lam + (1.0 - r) / d if d > 0.0 else np.inf


@nb.njit(cache=True, inline="always")
def _set_candidate(c, r, d, lam, cf, tree):
    cf[0, c] = r
    cf[1, c] = d
    cf[2, c] = lam
    cf[3, c] = _level(r, d, lam)
    _tree_set(tree, c, cf[3, c])


@nb.njit(cache=True, inline="always")
def _dedupe_sorted(a):
    """Compact the sorted array ``a`` to its distinct values, in place; returns
    their number."""
    u = 0
    for t in range(len(a)):
        if t == 0 or a[t] != a[t - 1]:
            a[u] = a[t]
            u += 1
    return u


@nb.njit(cache=True)
def next_event(cand, cf, tree, rbuf, n_r, lam, batch_q):
    """One step of the event-driven ramp (:func:`woodgen.simulation.simulate`) over
    the candidate springs (:func:`ramp_candidates`; the others cannot reach their
    limit before the end of the ramp), from their cached ratios: ``r = cf[0] + (lam
    - cf[2]) cf[1]`` at load level ``lam``, the displacement being ``u(lam) + (lam'
    - lam) du`` between events (a local update refreshes the caches it touches,
    :func:`refresh_candidates`; a broken candidate is dropped,
    :func:`drop_candidates`).

    If the largest ratio, ``rmax``, is >= 1 (only the candidates refreshed since
    the last search, ``rbuf[:n_r]``, can be) the springs with ``r >= max(1, batch_q
    rmax)`` break at this load; otherwise the ramp goes on to the lowest level at
    which a candidate reaches 1 (the tree's minimum), and every candidate reaching
    it within 1e-9 of that load step breaks there. Returns ``(rmax, smin, sel,
    n_keep)``: ``smin`` the load step to the event (inf if none; 0 when rmax >= 1),
    ``sel`` the sorted spring indices to break (empty if smin is inf), and the
    refreshed candidates still over their limit but not selected, kept at
    ``rbuf[:n_keep]`` for the next search."""
    rmax = -np.inf
    for t in range(n_r):
        c = rbuf[t]
        r = cf[0, c] + (lam - cf[2, c]) * cf[1, c]
        if r > rmax:
            rmax = r
    if rmax >= 1.0:
        thr = max(1.0, batch_q * rmax)
        k = 0
        for t in range(n_r):
            c = rbuf[t]
            if cf[0, c] + (lam - cf[2, c]) * cf[1, c] >= thr:
                k += 1
        sel = np.empty(k, dtype=np.int64)
        k = 0
        keep = 0
        for t in range(n_r):
            c = rbuf[t]
            r = cf[0, c] + (lam - cf[2, c]) * cf[1, c]
            if r >= thr:
                sel[k] = cand[c]
                k += 1
            elif r >= 1.0:
                rbuf[keep] = c
                keep += 1
        # a candidate refreshed from both its nodes appears twice: keep each once
        # (so rbuf never holds more than the candidates plus one update's refreshes)
        rbuf[:keep].sort()
        keep = _dedupe_sorted(rbuf[:keep])
        sel.sort()
        return rmax, 0.0, sel[:_dedupe_sorted(sel)].copy(), keep
    lev = tree[1]
    if lev == np.inf:
        return rmax, np.inf, np.empty(0, dtype=np.int64), 0
    smin = max(lev - lam, 0.0)
    lim = lam + smin * (1.0 + 1e-9) + 1e-12
    k = _tree_collect(tree, lim, rbuf, True)
    pos = np.empty(k, dtype=np.int64)
    _tree_collect(tree, lim, pos, False)
    sel = np.empty(k, dtype=np.int64)
    for t in range(k):
        sel[t] = cand[pos[t]]
    sel.sort()
    return rmax, smin, sel, 0


@nb.njit(cache=True, inline="always")
def _spring_ratio(s, u, du, springs, n, g_prev, dg, lam, den):
    """Spring s's stress/strength ratio at load level lam, ``(ext(u) - g_prev - lam
    dg) / den``, and its rate per unit load, ``(ext(du) - dg) / den`` (``u`` at
    level lam at both its nodes)."""
    i = springs[s, 0]
    j = springs[s, 1]
    e0 = n[s, 0] * (u[j, 0] - u[i, 0]) + n[s, 1] * (u[j, 1] - u[i, 1])
    e1 = n[s, 0] * (du[j, 0] - du[i, 0]) + n[s, 1] * (du[j, 1] - du[i, 1])
    return (e0 - (g_prev[s] + lam * dg[s])) / den[s], (e1 - dg[s]) / den[s]


@nb.njit(cache=True)
def ramp_candidates(u, du, springs, n, g_prev, dg, lam, den, broken, margin, slot, cand, cf, tree, rbuf, hw):
    """The springs that can reach their limit before the end of the ramp: intact,
    with ``max(r(lam), r(1)) >= 1 - margin`` (the ratio is linear in the load
    level while the displacement is ``u + (lam' - lam) du``; ``u`` at level
    ``lam`` everywhere). Fills the event queue (:func:`event_queue`) with them,
    all counted as refreshed (``rbuf``), sets ``slot[s]`` to each one's position
    (-1 for the others) and returns the count. Springs whose neighbourhood a
    local update later changes are added by :func:`refresh_candidates`.

    ``hw``: the queue's count before this call (0 for a new queue). Leaves from
    there on are already infinite, so only the leaves and tree nodes below
    ``max(count, hw)`` are rewritten: a search usually keeps a handful of
    candidates (median 2 at 50,000 nodes), and resetting the whole tree took
    about a fifth of a call there (0.5 of 2.4 ms) and 3.3 ms at 200,000 nodes
    (2^21 entries). The tree's values, and so every event, are the same."""
    m = springs.shape[0]
    cnt = 0
    for s in range(m):
        slot[s] = -1
        if broken[s]:
            continue
        r, d = _spring_ratio(s, u, du, springs, n, g_prev, dg, lam, den)
        if max(r, r + (1.0 - lam) * d) >= 1.0 - margin:
            slot[s] = cnt
            cand[cnt] = s
            cf[0, cnt] = r
            cf[1, cnt] = d
            cf[2, cnt] = lam
            cf[3, cnt] = _level(r, d, lam)
            tree[len(tree) // 2 + cnt] = cf[3, cnt]
            rbuf[cnt] = cnt
            cnt += 1
    p = len(tree) // 2
    top = max(cnt, hw)
    for q in range(cnt, top):
        tree[p + q] = np.inf  # the last search's candidates beyond this one's
    if top == 0:
        return cnt
    lo = p
    hi = p + top - 1
    while lo > 1:  # the ancestors of leaves [0, top), level by level
        lo >>= 1
        hi >>= 1
        for i in range(lo, hi + 1):
            a = tree[2 * i]
            b = tree[2 * i + 1]
            tree[i] = a if a < b else b
    return cnt


@nb.njit(cache=True)
def refresh_candidates(cnt, n_r, patch, ptr, spr, u, du, springs, n, g_prev, dg, lam, den, broken, margin,
                       slot, cand, cf, tree, rbuf):
    """After a local update of ``u`` and ``du`` at the ``patch`` nodes (``u`` at
    level ``lam`` there and at their neighbours, :func:`advance_nodes`): refresh
    the cached ratios of the candidate springs at those nodes and append those
    not yet candidates that can now reach their limit (the
    :func:`ramp_candidates` rule, applied to the only springs whose ratios the
    update changed); each is recorded as refreshed in ``rbuf``. In place; returns
    the new ``(count, n_refreshed)``."""
    for q in range(len(patch)):
        a = patch[q]
        for e in range(ptr[a], ptr[a + 1]):
            s = spr[e]
            if broken[s]:
                continue
            r, d = _spring_ratio(s, u, du, springs, n, g_prev, dg, lam, den)
            c = slot[s]
            if c < 0:
                if max(r, r + (1.0 - lam) * d) < 1.0 - margin:
                    continue
                c = cnt
                slot[s] = c
                cand[c] = s
                cnt += 1
            _set_candidate(c, r, d, lam, cf, tree)
            rbuf[n_r] = c
            n_r += 1
    return cnt, n_r


@nb.njit(cache=True)
def drop_candidates(springs_broken, slot, cf, tree):
    """Take broken springs out of the event search."""
    for s in springs_broken:
        _drop_candidate(s, slot, cf, tree)


@nb.njit(cache=True, inline="always")
def _drop_candidate(s, slot, cf, tree):
    """Take broken spring s out of the event search (if it is a candidate)."""
    c = slot[s]
    if c >= 0:
        cf[0, c] = -np.inf
        cf[1, c] = 0.0
        cf[3, c] = np.inf
        _tree_set(tree, c, np.inf)


@nb.njit(cache=True)
def advance_nodes(patch, ptr, nbr, u, lam_n, du, lam):
    """Bring the displacement ``u`` of the ``patch`` nodes and their neighbours to
    load level ``lam`` along ``du``: node a holds its value at level ``lam_n[a]``
    (the ramp advances the load without touching every node, only those a local
    update is about to read)."""
    for q in range(len(patch)):
        a = patch[q]
        for e in range(ptr[a] - 1, ptr[a + 1]):
            b = a if e < ptr[a] else nbr[e]
            t = lam - lam_n[b]
            if t != 0.0:
                u[b, 0] += t * du[b, 0]
                u[b, 1] += t * du[b, 1]
                lam_n[b] = lam


def at_level(u, lam_n, du, lam):
    """(N, 2) displacement at load level ``lam`` of the lazily advanced ``u``
    (:func:`advance_nodes`)."""
    return u + (lam - lam_n)[:, None] * du


def next_event_np(u_a, du, springs, n, g_prev, dg, lam, den, broken, batch_q, cand=None):
    """numpy twin of :func:`next_event` (``cand`` None: every spring)."""
    if cand is not None:
        keep = np.zeros(len(springs), dtype=bool)
        keep[cand] = True
        broken = broken | ~keep
    r_a = np.where(broken, -np.inf, (spring_extension_np(u_a, springs, n) - (g_prev + lam * dg)) / den)
    rmax = float(r_a.max())
    if rmax >= 1.0:
        return rmax, 0.0, np.flatnonzero(r_a >= max(1.0, batch_q * rmax)).astype(np.int64)
    dr = (spring_extension_np(du, springs, n) - dg) / den
    with np.errstate(divide="ignore", invalid="ignore"):
        step = np.where((dr > 0) & ~broken, (1.0 - r_a) / dr, np.inf)
    smin = float(step.min())
    if not np.isfinite(smin):
        return rmax, np.inf, np.zeros(0, dtype=np.int64)
    sel = step <= smin * (1.0 + 1e-9) + 1e-12
    sel[int(np.argmin(step))] = True
    return rmax, smin, np.flatnonzero(sel).astype(np.int64)


# --- cohesive sawtooth (woodgen.softening) ----------------------------------

@nb.njit(cache=True, inline="always")
def _tooth(mu, teeth, i):
    """Tooth ``i`` (float; 0 = intact) of one spring: ``(d_i, kappa_i)``, see
    :func:`woodgen.softening.tooth`."""
    if i <= 0.0:
        return 1.0, 1.0
    d = 1.0 + i * (mu - 1.0) / teeth
    return d, (mu - d) / (mu - 1.0) / d


@nb.njit(cache=True)
def tooth(mu, teeth, i):
    """Elementwise :func:`woodgen.softening.tooth`: ``(d, kappa)`` of tooth ``i[s]``
    (float64) of springs with envelope end ``mu[s]`` and ``teeth[s]`` teeth."""
    m = len(mu)
    d = np.empty(m)
    kappa = np.empty(m)
    for s in range(m):
        d[s], kappa[s] = _tooth(mu[s], teeth[s], i[s])
    return d, kappa


def tooth_np(mu, teeth, i):
    """numpy twin of :func:`tooth`."""
    mu = np.asarray(mu, dtype=float)
    i = np.asarray(i, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = 1.0 + i * (mu - 1.0) / teeth
        kappa = (mu - d) / (mu - 1.0) / d
    return np.where(i > 0, d, 1.0), np.where(i > 0, kappa, 1.0)


@nb.njit(cache=True, inline="always")
def _sawtooth_work(mu, teeth):
    w = 0.5
    d_prev = 1.0
    for i in range(1, teeth):
        d, kappa = _tooth(mu, teeth, float(i))
        w += 0.5 * kappa * (d * d - d_prev * d_prev)
        d_prev = d
    return w


@nb.njit(cache=True)
def sawtooth_work(mu, teeth):
    """Work, in units of ``F_c D_c``, to take each spring through all its teeth to
    broken: each tooth loads along its secant stiffness from the previous peak's
    elongation to its own, and the spring breaks at its last peak (0.5 for one
    tooth: brittle)."""
    out = np.empty(len(mu))
    for s in range(len(mu)):
        out[s] = _sawtooth_work(mu[s], teeth[s])
    return out


def sawtooth_work_np(mu, teeth):
    """numpy twin of :func:`sawtooth_work`."""
    w = np.full(mu.shape, 0.5)
    d_prev = np.ones_like(mu)
    for i in range(1, int(teeth.max(initial=1))):
        d, kappa = tooth_np(mu, teeth, np.full(mu.shape, i))
        on = i < teeth
        w += np.where(on, 0.5 * kappa * (d * d - d_prev * d_prev), 0.0)
        d_prev = np.where(on, d, d_prev)
    return w


@nb.njit(cache=True)
def sawtooth_envelope(target, teeth, iterations):
    """Envelope end ``mu`` (over ``D_c``) for which each spring's sawtooth of
    ``teeth`` teeth dissipates ``target`` (units of ``F_c D_c``, > 0.5): the work
    grows with ``mu`` from 0.5 at 1, so ``hi`` doubles from ``2 target`` until it
    brackets the target, then ``iterations`` bisection steps."""
    mu = np.empty(len(target))
    for s in range(len(target)):
        t = target[s]
        lo = 1.0
        hi = 2.0 * t
        while _sawtooth_work(hi, teeth[s]) < t:
            hi *= 2.0
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            if _sawtooth_work(mid, teeth[s]) < t:
                lo = mid
            else:
                hi = mid
        mu[s] = 0.5 * (lo + hi)
    return mu


def sawtooth_envelope_np(target, teeth, iterations):
    """numpy twin of :func:`sawtooth_envelope` (all springs at once)."""
    lo, hi = np.ones_like(target), 2.0 * target
    while True:
        short = sawtooth_work_np(hi, teeth) < target
        if not short.any():
            break
        hi[short] *= 2.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        low = sawtooth_work_np(mid, teeth) < target
        lo = np.where(low, mid, lo)
        hi = np.where(low, hi, mid)
    return 0.5 * (lo + hi)


# --- crack direction: principal axis of nearby crack midpoints ---------------

@nb.njit(cache=True)
def local_axis_cos2(mids, group, win2, radial, fallback):
    """cos^2 of the angle between a crack's local direction and the local radial
    at each broken spring: the principal axis of the midpoints ``mids`` (B, 2) of
    the same crack (``group``) within ``sqrt(win2)`` of it, from their 2x2
    covariance in closed form; ``fallback`` where fewer than 3 are near or they
    coincide. Neighbours are found on a grid of cells ``sqrt(win2)`` wide (the
    3 x 3 cells around a point hold every midpoint within the window)."""
    nb_ = mids.shape[0]
    out = np.empty(nb_)
    if nb_ == 0:
        return out
    h = np.sqrt(win2)
    x0 = mids[:, 0].min()
    y0 = mids[:, 1].min()
    cx = np.empty(nb_, dtype=np.int64)
    cy = np.empty(nb_, dtype=np.int64)
    for a in range(nb_):
        cx[a] = int((mids[a, 0] - x0) / h)
        cy[a] = int((mids[a, 1] - y0) / h)
    ny = cy.max() + 3
    key = (cx + 1) * ny + (cy + 1)
    order = np.argsort(key, kind="mergesort")
    skey = key[order]
    for a in range(nb_):
        px = mids[a, 0]
        py = mids[a, 1]
        cnt = 0.0
        sx = 0.0
        sy = 0.0
        sxx = 0.0
        syy = 0.0
        sxy = 0.0
        for ddx in range(-1, 2):
            for ddy in range(-1, 2):
                kk = (cx[a] + 1 + ddx) * ny + (cy[a] + 1 + ddy)
                lo = np.searchsorted(skey, kk)
                for q in range(lo, nb_):
                    if skey[q] != kk:
                        break
                    b = order[q]
                    if group[b] != group[a]:
                        continue
                    dx = mids[b, 0] - px
                    dy = mids[b, 1] - py
                    if dx * dx + dy * dy <= win2:
                        cnt += 1.0
                        sx += dx
                        sy += dy
                        sxx += dx * dx
                        syy += dy * dy
                        sxy += dx * dy
        cxx = sxx - sx * sx / cnt
        cyy = syy - sy * sy / cnt
        cxy = sxy - sx * sy / cnt
        if cnt < 3.0 or cxx + cyy <= 0.0:
            out[a] = fallback[a]
            continue
        phi = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
        c = np.cos(phi) * radial[a, 0] + np.sin(phi) * radial[a, 1]
        out[a] = c * c
    return out


def local_axis_cos2_np(mids, group, win2, radial, fallback, block=1024):
    """numpy twin of :func:`local_axis_cos2`: per crack, all pairs of its
    midpoints, ``block`` rows at a time."""
    out = np.empty(len(mids))
    for gval in np.unique(group):
        sel = np.flatnonzero(group == gval)
        out[sel] = _axis_cos2_one(mids[sel], win2, radial[sel], fallback[sel], block)
    return out


def _axis_cos2_one(mg, win2, radial, fallback, block):
    """cos^2 of the angle between a crack's local direction and the local radial,
    at each of its broken springs.

    The local direction at a spring is the principal axis of the crack's spring
    midpoints ``mg`` (B, 2) within ``sqrt(win2)`` of it (closed form for the 2x2
    covariance, all springs at once, ``block`` rows at a time); ``fallback``
    where fewer than 3 midpoints are near or they coincide."""
    n = len(mg)
    out = np.empty(n)
    x, y = mg[:, 0], mg[:, 1]
    for a0 in range(0, n, block):
        p = mg[a0:a0 + block]
        # moments about each row's own point (keeps the sums small)
        dx = x[None, :] - p[:, 0:1]
        dy = y[None, :] - p[:, 1:2]
        w = (dx * dx + dy * dy <= win2).astype(float)
        cnt = w.sum(axis=1)
        sx, sy = (w * dx).sum(axis=1), (w * dy).sum(axis=1)
        cxx = (w * dx * dx).sum(axis=1) - sx * sx / cnt
        cyy = (w * dy * dy).sum(axis=1) - sy * sy / cnt
        cxy = (w * dx * dy).sum(axis=1) - sx * sy / cnt
        phi = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
        r = radial[a0:a0 + block]
        c2 = (np.cos(phi) * r[:, 0] + np.sin(phi) * r[:, 1]) ** 2
        bad = (cnt < 3) | (cxx + cyy <= 0.0)
        out[a0:a0 + block] = np.where(bad, fallback[a0:a0 + block], c2)
    return out


@nb.njit(cache=True)
def strength_elongation(L0, g, bs, relax, d_now):
    """Elastic elongation at which a spring reaches its strength (the break ratio's
    denominator): the strain ``bs`` times its free length ``L0 + g``, divided by
    ``relax`` (creep: the stress is ``relax * k`` times the elongation) and scaled by
    its current tooth's peak ``d_now`` (softening). Springs' arrays or one spring's
    values."""
    return (L0 + g) * bs * d_now / relax


@nb.njit(cache=True)
def step_springs(sel, section, stage, n_teeth, broken, break_section, slot, cf, tree, k, k0, k_eff, psi,
                 env_mu, d_now, den, L0, g, bs, drops):
    """The springs ``sel`` (sorted, distinct) reached their limit: each steps to its
    next softening tooth, or breaks after its last (:func:`woodgen.simulation.simulate`'s
    event). In place: ``stage``; for the broken ones ``broken``, ``break_section``
    (= ``section``), ``k = k_eff = 0`` and out of the event search; for the
    softened ones the tooth's stiffness ``k = k0 kappa``, ``k_eff = k psi``, its
    peak ``d_now`` and the ratio's denominator (:func:`strength_elongation`).
    ``drops[q]`` gets spring ``sel[q]``'s stiffness drop over its intact
    stiffness. Returns ``(broken, softened)`` counts. The same arithmetic as the
    numpy statements it replaces (:func:`step_springs_np`), to the bit."""
    n_done = 0
    n_soft = 0
    for q in range(len(sel)):
        s = sel[q]
        before = k[s] / k0[s]
        stage[s] += 1
        if stage[s] >= n_teeth[s]:
            broken[s] = True
            break_section[s] = section
            _drop_candidate(s, slot, cf, tree)
            k[s] = 0.0
            k_eff[s] = 0.0
            n_done += 1
        else:
            d, kap = _tooth(env_mu[s], n_teeth[s], float(stage[s]))
            k[s] = k0[s] * kap
            k_eff[s] = k[s] * psi[s]
            d_now[s] = d
            den[s] = strength_elongation(L0[s], g[s], bs[s], psi[s], d)
            n_soft += 1
        drops[q] = before - k[s] / k0[s]
    return n_done, n_soft


def step_springs_np(sel, section, stage, n_teeth, broken, break_section, slot, cf, tree, k, k0, k_eff, psi,
                    env_mu, d_now, den, L0, g, bs, drops):
    """numpy twin of :func:`step_springs` (the statements it replaced)."""
    k_before = k[sel] / k0[sel]
    stage[sel] += 1
    last = stage[sel] >= n_teeth[sel]
    done, soft = sel[last], sel[~last]
    broken[done] = True
    break_section[done] = section
    drop_candidates(done, slot, cf, tree)
    k[done] = 0.0
    k_eff[done] = 0.0
    if len(soft):
        d_soft, kap = tooth(np.ascontiguousarray(env_mu[soft]), n_teeth[soft].astype(np.int64),
                            stage[soft].astype(np.float64))
        k[soft] = k0[soft] * kap
        k_eff[soft] = k[soft] * psi[soft]
        d_now[soft] = d_soft
        den[soft] = strength_elongation(L0[soft], g[soft], bs[soft], psi[soft], d_soft)
    drops[:len(sel)] = k_before - k[sel] / k0[sel]
    return len(done), len(soft)


@nb.njit(cache=True)
def event_seeds(sel, springs):
    """The distinct nodes of the springs ``sel``, sorted (int64): a local update's
    seeds (``np.unique(springs[sel].ravel())``)."""
    a = np.empty(2 * len(sel), dtype=np.int64)
    for q in range(len(sel)):
        a[2 * q] = springs[sel[q], 0]
        a[2 * q + 1] = springs[sel[q], 1]
    a.sort()
    m = 0
    for t in range(len(a)):
        if t == 0 or a[t] != a[t - 1]:
            a[m] = a[t]
            m += 1
    return a[:m]
