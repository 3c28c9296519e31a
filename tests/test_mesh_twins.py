"""Every kernel of the mesh stage (woodgen/mesh/_kernels.py) has a numpy twin in
tests/twins/mesh.py; tests/test_mesh.py compares them on a lattice."""

import inspect

import twins.mesh as T
from woodgen.mesh import _kernels as K


def test_every_mesh_kernel_has_a_twin():
    public = {name for name, obj in vars(K).items()
              if callable(obj) and not name.startswith("_") and getattr(obj, "__module__", None) == K.__name__}
    assert public, "no kernels found: the module moved?"
    for name in public:
        twin = getattr(T, f"{name}_np")
        assert list(inspect.signature(twin).parameters) == list(inspect.signature(getattr(K, name)).parameters)
