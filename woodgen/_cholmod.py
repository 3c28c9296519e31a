"""CHOLMOD called directly (ctypes), so its factorisations and solves release the GIL.

kvxopt's ``cholmod`` module holds the GIL for the length of every call, so two
threads of CHOLMOD work take as long as one after the other (measured: 1.26 vs
0.99 s). ctypes releases the GIL around every foreign call: with this binding a
factor solve on one thread runs beside Python or numba work, or another solve,
on another.

It calls the very library kvxopt links (``kvxopt.libs/libcholmod-*.so``, as
loaded by kvxopt's module, so with the same BLAS), the same functions with the
same options as kvxopt's ``cholmod.symbolic``, ``numeric`` and ``solve``
(``cholmod_l_analyze_p`` with no user ordering, ``cholmod_l_factorize``,
``cholmod_l_solve(CHOLMOD_A)`` on one column; supernodal, postordered, printing
off). So the factor, and every solve, are the same to the bit as kvxopt's
(tested).

The ``cholmod_common`` struct is opaque here except for the few leading fields set
or checked (CHOLMOD 3.x layout); :func:`available` verifies them against their
documented defaults after ``cholmod_l_start`` and the binding is not used when
they differ (another CHOLMOD build), nor when the library is not found.
``cholmod_sparse`` and ``cholmod_dense`` are small public structs, declared
below. Each thread uses its own ``cholmod_common`` (its workspace), as CHOLMOD
requires; a factor may be read by several threads' solves at once.
"""

from __future__ import annotations

import ctypes as C
import glob
import os
import threading

import numpy as np

_CHOLMOD_LONG = 2
_CHOLMOD_REAL = 1
_CHOLMOD_DOUBLE = 0
_CHOLMOD_A = 0
_CHOLMOD_SUPERNODAL = 2
_COMMON_BYTES = 1 << 16  # > sizeof(cholmod_common) (about 2.5 KB in CHOLMOD 3)


class _Sparse(C.Structure):
    _fields_ = [("nrow", C.c_size_t), ("ncol", C.c_size_t), ("nzmax", C.c_size_t),
                ("p", C.c_void_p), ("i", C.c_void_p), ("nz", C.c_void_p), ("x", C.c_void_p),
                ("z", C.c_void_p), ("stype", C.c_int), ("itype", C.c_int), ("xtype", C.c_int),
                ("dtype", C.c_int), ("sorted", C.c_int), ("packed", C.c_int)]


class _Dense(C.Structure):
    _fields_ = [("nrow", C.c_size_t), ("ncol", C.c_size_t), ("nzmax", C.c_size_t), ("d", C.c_size_t),
                ("x", C.c_void_p), ("z", C.c_void_p), ("xtype", C.c_int), ("dtype", C.c_int)]


_lib = None
_lib_error = None
_local = threading.local()


def _load():
    global _lib, _lib_error
    if _lib is not None or _lib_error is not None:
        return _lib
    try:
        import kvxopt
        # kvxopt's module first: it loads libcholmod with OpenBLAS ahead of the
        # ATLAS the library itself names, so libcholmod's BLAS calls resolve to
        # OpenBLAS (pinned to one thread, _linalg); loaded here first, they would
        # resolve to ATLAS, whose kernels round differently (measured: other bits)
        from kvxopt import cholmod as _kvx_cholmod  # noqa: F401

        libdir = os.path.join(os.path.dirname(kvxopt.__file__), "..", "kvxopt.libs")
        paths = sorted(glob.glob(os.path.join(libdir, "libcholmod*.so*")))
        if not paths:
            raise OSError("no libcholmod next to kvxopt")
        lib = C.CDLL(paths[0])
        vp = C.c_void_p
        lib.cholmod_l_start.argtypes = [vp]
        lib.cholmod_l_start.restype = C.c_int
        lib.cholmod_l_analyze_p.argtypes = [C.POINTER(_Sparse), vp, vp, C.c_size_t, vp]
        lib.cholmod_l_analyze_p.restype = vp
        lib.cholmod_l_factorize.argtypes = [C.POINTER(_Sparse), vp, vp]
        lib.cholmod_l_factorize.restype = C.c_int
        lib.cholmod_l_solve.argtypes = [C.c_int, vp, C.POINTER(_Dense), vp]
        lib.cholmod_l_solve.restype = C.POINTER(_Dense)
        lib.cholmod_l_free_dense.argtypes = [C.POINTER(C.POINTER(_Dense)), vp]
        lib.cholmod_l_free_dense.restype = C.c_int
        lib.cholmod_l_free_factor.argtypes = [C.POINTER(vp), vp]
        lib.cholmod_l_free_factor.restype = C.c_int
        _lib = lib
        _common()  # checks the layout
    except Exception as exc:  # noqa: BLE001 - fall back to kvxopt's module
        _lib, _lib_error = None, exc
    return _lib


def _common():
    """This thread's cholmod_common (started, supernodal, printing off)."""
    c = getattr(_local, "common", None)
    if c is not None:
        return c
    buf = C.create_string_buffer(_COMMON_BYTES)
    if not _lib.cholmod_l_start(buf):
        raise OSError("cholmod_l_start failed")
    raw = buf.raw
    d = np.frombuffer(raw, dtype=np.float64, count=6)
    z = np.frombuffer(raw, dtype=np.uint64, count=6)
    i = np.frombuffer(raw, dtype=np.int32)
    # defaults of CHOLMOD 3's leading fields: dbound 0, grow0 1.2, grow1 1.2,
    # grow2 5, maxrank 8, supernodal_switch 40, supernodal AUTO (1), print 3
    if not (d[0] == 0.0 and d[1] == 1.2 and d[2] == 1.2 and z[3] == 5 and z[4] == 8 and d[5] == 40.0
            and i[12] == 1 and i[36] == 3):
        raise OSError("unexpected cholmod_common layout")
    C.memmove(C.addressof(buf) + 48, C.byref(C.c_int(_CHOLMOD_SUPERNODAL)), 4)  # supernodal
    C.memmove(C.addressof(buf) + 144, C.byref(C.c_int(0)), 4)  # print
    _local.common = buf
    return buf


def available() -> bool:
    """True when the direct binding can be used (else kvxopt's module is)."""
    return _load() is not None


class Factor:
    """Supernodal Cholesky factor of a symmetric positive definite matrix given by
    its lower triangle in compressed columns (``indptr``, ``indices`` int64, fixed
    pattern); :meth:`refactor` takes new values, :meth:`solve` applies ``A^-1``.
    The GIL is released inside every CHOLMOD call."""

    def __init__(self, n: int, indptr: np.ndarray, indices: np.ndarray, data: np.ndarray):
        if _load() is None:
            raise OSError(f"CHOLMOD binding unavailable: {_lib_error}")
        self.n = int(n)
        self._p = np.ascontiguousarray(indptr, dtype=np.int64)
        self._i = np.ascontiguousarray(indices, dtype=np.int64)
        self._x = np.ascontiguousarray(data, dtype=np.float64).copy()
        self._a = _Sparse(self.n, self.n, len(self._i), self._p.ctypes.data, self._i.ctypes.data, None,
                          self._x.ctypes.data, None, -1, _CHOLMOD_LONG, _CHOLMOD_REAL, _CHOLMOD_DOUBLE, 1, 1)
        self._L = C.c_void_p(_lib.cholmod_l_analyze_p(C.byref(self._a), None, None, 0, _common()))
        if not self._L.value:
            raise MemoryError("CHOLMOD symbolic analysis failed")
        self.refactor(data)

    def refactor(self, data: np.ndarray) -> None:
        """Numeric factorisation with new values on the same pattern."""
        self._x[:] = data
        ok = _lib.cholmod_l_factorize(C.byref(self._a), self._L, _common())
        minor = C.cast(self._L, C.POINTER(C.c_size_t))[1]  # cholmod_factor.minor
        if not ok:
            raise MemoryError("CHOLMOD factorisation failed")
        if minor < self.n:
            raise ArithmeticError(f"matrix not positive definite (column {minor})")

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``A^-1 b`` for one right-hand side (n,), float64."""
        b = np.ascontiguousarray(b, dtype=np.float64)
        bd = _Dense(self.n, 1, self.n, self.n, b.ctypes.data, None, _CHOLMOD_REAL, _CHOLMOD_DOUBLE)
        c = _common()
        x = _lib.cholmod_l_solve(_CHOLMOD_A, self._L, C.byref(bd), c)
        if not x:
            raise MemoryError("CHOLMOD solve failed")
        try:
            out = np.ctypeslib.as_array(C.cast(x.contents.x, C.POINTER(C.c_double)), shape=(self.n,)).copy()
        finally:
            _lib.cholmod_l_free_dense(C.byref(x), c)
        return out

    def __del__(self):
        lib, L = _lib, getattr(self, "_L", None)
        if lib is not None and L is not None and L.value:
            lib.cholmod_l_free_factor(C.byref(L), _common())
