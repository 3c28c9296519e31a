"""Exporters: one registry of the formats woodgen writes, keyed by file extension.

Each format declares itself once, as a :class:`~woodgen.export.format.Format`
(:mod:`woodgen.export.usd_format`, :mod:`woodgen.export.gltf_format`): its name,
its extensions, every file an output writes (:meth:`Format.files`), the mesh
topology it needs, its validator, and its writer module's two entries:

* ``write(meshes, spec, path, *, result, look=None, section=None, age=None)
  -> list[Path]``: write the file, returning every path written (the output
  first, then side files: a USD payload layer, texture PNGs);
* ``look_request(result, meshes, spec, section=None, age=None)``: what the file
  needs of the appearance stage (:class:`~woodgen.appearance.LookRequest`), so
  the pipeline bakes every texture set once for all outputs and passes the
  :class:`~woodgen.appearance.Look` to ``write``.

The registry is light: the writers (and pxr) load when first called. The
pipeline, the farm, ``woodgen validate``, ``woodgen render`` and the CLI's help
read it.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import WoodgenError
from .format import Format, OutputFile
from .gltf_format import FORMAT as _GLTF
from .usd_format import FORMAT as _USD

#: Every format, in the order the CLI lists them.
FORMATS = (_USD, _GLTF)


def _by_extension(extensions_of) -> dict:
    """{extension: Format}; each extension may be declared by one format only."""
    out = {}
    for fmt in FORMATS:
        for ext in extensions_of(fmt):
            if ext in out or ext != ext.lower() or not ext.startswith("."):
                raise ValueError(f"extension {ext!r}: declared twice, or not lower case "
                                 f"after a dot")
            out[ext] = fmt
    return out


#: {extension: Format} of the files woodgen writes.
EXTENSIONS = _by_extension(lambda f: f.extensions)
#: {extension: Format} of the files the tools read (also ``.gltf``).
READABLE = _by_extension(lambda f: f.extensions + f.reads)


def check_extension(path) -> str:
    """The lower-case extension of an output path; :class:`WoodgenError` for one
    woodgen does not write (no format module is imported)."""
    ext = Path(path).suffix.lower()
    if ext not in EXTENSIONS:
        raise WoodgenError(f"unknown output extension '{ext or path}' "
                           f"(known: {', '.join(sorted(EXTENSIONS))})")
    return ext


def exporter_for(path) -> Format:
    """The :class:`Format` of an output path. Raises :class:`WoodgenError` for an
    unknown extension."""
    return EXTENSIONS[check_extension(path)]


def output_files(path, spec) -> list[OutputFile]:
    """Every file the output at ``path`` writes under ``spec``, the output first."""
    return exporter_for(path).files(path, spec)


def _same_file(path) -> tuple[str, str]:
    """(key, resolved path) of where ``path`` lands: ``..`` and symlinks
    resolved, and case folded, since names that differ only in case are one file
    on case-insensitive file systems (macOS, Windows)."""
    try:
        resolved = str(Path(path).resolve())
    except (OSError, RuntimeError):  # a symlink loop
        resolved = os.path.abspath(path)
    return os.path.normcase(resolved).casefold(), resolved


def check_collisions(paths, spec) -> None:
    """Raise :class:`WoodgenError` when one output would overwrite another's files.

    Every file each output writes (:func:`output_files`: the output, a payload
    layer, a textures folder) is compared with every other output's; the same
    file after resolving ``..``, symlinks and case is a collision, unless both
    outputs declare it shared with equal keys (they write the same bytes there).
    The message names both outputs.
    """
    seen = {}  # key -> (output, OutputFile, resolved)
    for out in paths:
        for f in output_files(out, spec):
            key, resolved = _same_file(f.path)
            if key not in seen:
                seen[key] = (out, f, resolved)
                continue
            first, g, resolved0 = seen[key]
            if f.shared is not None and f.shared == g.shared:
                continue
            raise WoodgenError(_collision_text(first, g, out, f, resolved0 != resolved))


def _collision_text(a, fa: OutputFile, b, fb: OutputFile, case_only: bool) -> str:
    if fa.role == fb.role == "asset":
        text = f"output {b} given twice" + (f" (as {a} and {b})" if str(a) != str(b) else "")
    else:
        roles = " and ".join(f"the {f.role} of {o}" for f, o in ((fa, a), (fb, b)) if f.role != "asset")
        text = f"outputs {a} and {b} would both write {fb.path} ({roles})"
    if case_only:  # same key, different resolved names: they differ in case only
        text += "; names that differ only in case are one file on macOS and Windows"
    return text
