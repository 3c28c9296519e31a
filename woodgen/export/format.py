"""What a format declares to the exporter registry (:mod:`woodgen.export`).

A :class:`Format` is light: it names its writer, its look request and its
validator by module, and imports them (and so pxr) only when called, so the
registry, the CLI's help and the farm's checks load none of them.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Hashable


@dataclass(frozen=True)
class OutputFile:
    """One file (or folder of files) an output writes.

    Attributes
    ----------
    path : Path
        Where it lands, built from the output path as given (not resolved).
    role : str
        What it is, for messages: 'asset', 'payload layer', 'textures folder'.
    folder : bool
        A folder of files rather than one file.
    shared : hashable or None
        None: only this output may write it. Otherwise two outputs of one run
        whose entries at the same path carry equal ``shared`` values write the
        same bytes there, so they may share it (two USD layers with one stem
        share their textures folder).
    """

    path: Path
    role: str
    folder: bool = False
    shared: Hashable | None = None


def _attribute(ref: str):
    """The object named by ``'package.module:name'``, imported now."""
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class Format:
    """One output format: everything the pipeline, the farm, the tools and the CLI
    need to know of it.

    Attributes
    ----------
    key : str
        Short name ('usd', 'gltf'); also what the render job calls the asset kind.
    name : str
        Display name ('OpenUSD', 'glTF').
    extensions : tuple of str
        The lower-case extensions woodgen writes in this format.
    reads : tuple of str
        Further extensions the tools (validate, render) read as this format.
    writer : str
        The module holding ``write`` and ``look_request``.
    validator : str
        ``'module:function'``: ``function(path) -> list[str]`` of problems.
    files : callable
        ``files(path, spec) -> list[OutputFile]``: every file the output at
        ``path`` writes under ``spec``, the output itself first.
    topology : callable
        ``topology(spec)``: the mesh topology the format needs, 'stable' or
        'varying', or None for the spec's.
    """

    key: str
    name: str
    extensions: tuple
    writer: str
    validator: str
    files: Callable
    topology: Callable = field(default=lambda spec: None)
    reads: tuple = ()

    def write(self, meshes, spec, path, *, result, look=None, section=None, age=None) -> list[Path]:
        """Write the output at ``path``; every path written, the output first.

        ``meshes``: the mesh builder's sequence in :attr:`topology`; ``result``:
        the simulation; ``look``: the appearance stage's output for
        :meth:`look_request` (computed when None); ``section`` / ``age``: a
        static asset of that Section or age instead of the animation.
        """
        return _attribute(f"{self.writer}:write")(meshes, spec, path, result=result, look=look,
                                                  section=section, age=age)

    def look_request(self, result, meshes, spec, section=None, age=None):
        """What the output needs of the appearance stage
        (:class:`~woodgen.appearance.LookRequest`)."""
        return _attribute(f"{self.writer}:look_request")(result, meshes, spec, section, age)

    def validate(self, path) -> list[str]:
        """Problems found in a file of this format; empty when valid."""
        return _attribute(self.validator)(Path(path))
