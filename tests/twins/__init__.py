"""Numpy twins of woodgen's numba kernels, one module per stage (simulation,
mesh, appearance); each twin is named after its kernel with ``_np``, and each
stage's ``tests/test_<stage>_twins.py`` checks that every public kernel has one."""
