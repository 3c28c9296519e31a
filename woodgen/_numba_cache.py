"""Where numba caches the compiled kernels, decided before numba is imported.

numba caches a ``cache=True`` kernel in the ``__pycache__`` folder next to its
module, else in the user's cache folder (``$XDG_CACHE_HOME/numba`` or
``~/.cache/numba``), and refuses to compile it when neither is writable (a
read-only install run with a read-only home: containers, render farm nodes).
:func:`ensure_numba_cache` then points ``NUMBA_CACHE_DIR`` at a private folder
under the temporary folder, so the kernels compile and are cached there. It
only looks at folders (numba is not imported) and leaves a ``NUMBA_CACHE_DIR``
the user set alone.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

#: The subpackages holding numba kernels (``cache=True``).
KERNEL_PACKAGES = ("simulation", "mesh", "appearance")


def _can_create(path: Path) -> bool:
    """Whether ``path`` is, or can be made as, a folder this process writes into."""
    path = Path(path)
    while not os.path.lexists(path):
        if path.parent == path:
            return False
        path = path.parent
    return path.is_dir() and os.access(path, os.W_OK | os.X_OK)


def default_cache_writable() -> bool:
    """Whether numba's own locations take the kernels' cache: every kernel
    package's ``__pycache__``, or else the user-wide cache folder."""
    here = Path(__file__).resolve().parent
    if all(_can_create(here / pkg / "__pycache__") for pkg in KERNEL_PACKAGES):
        return True
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path("~/.cache").expanduser()) / "numba"
    return _can_create(user)


def ensure_numba_cache() -> None:
    """Set ``NUMBA_CACHE_DIR`` to ``<tmp>/woodgen-numba-<uid>`` when numba's own
    locations are not writable (and the variable is not set). The folder is made
    private (0700); one that is not a folder of this user is not used."""
    if os.environ.get("NUMBA_CACHE_DIR") or default_cache_writable():
        return
    import tempfile

    uid = os.getuid() if hasattr(os, "getuid") else 0
    folder = Path(tempfile.gettempdir()) / f"woodgen-numba-{uid}"
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
        st = os.lstat(folder)
    except OSError:
        return
    if stat.S_ISDIR(st.st_mode) and st.st_uid == uid and os.access(folder, os.W_OK):
        os.environ["NUMBA_CACHE_DIR"] = str(folder)
