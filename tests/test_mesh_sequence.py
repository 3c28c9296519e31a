"""The mesh stage's output types: which Section a static asset shows (pick_section)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from woodgen.errors import WoodgenError
from woodgen.mesh import MeshSequence, pick_section

TIMES = [0.0, 0.25, 0.5, 1.0, 2.0, 5.0]


def _sequence(sections=range(len(TIMES))):
    """A MeshSequence of stand-in meshes (only ``section`` and ``time`` are read)."""
    meshes = [SimpleNamespace(section=s, time=TIMES[s]) for s in sections]
    return MeshSequence(meshes=meshes, topology="varying", times=np.array([m.time for m in meshes]))


def test_section_is_an_index_into_the_sequence():
    seq = _sequence()
    assert pick_section(seq, section=np.int64(4)) == 4 and pick_section(seq, section=2.0) == 2
    sub = _sequence([0, 2, 4])
    assert pick_section(sub, section=4) == 2
    with pytest.raises(WoodgenError, match=r"section 1 is not in the mesh sequence \(Sections 0..4\)"):
        pick_section(sub, section=1)


def test_age_picks_the_nearest_section():
    seq = _sequence()
    for age, want in [(0.4, 2), (0.375, 1), (100.0, 5), (-3.0, 0), (1.5, 3), (np.float32(0.3), 1)]:
        assert pick_section(seq, age=age) == want, age  # ties go to the earlier Section


@pytest.mark.parametrize("kw, msg", [
    (dict(section=9), "section 9"), (dict(section=1.5), "whole number"), (dict(section=True), "whole number"),
    (dict(age="old"), "finite"), (dict(age=float("nan")), "finite"), (dict(age=True), "finite"),
    (dict(section=1, age=1.0), "not both"),
])
def test_bad_requests_raise(kw, msg):
    with pytest.raises(WoodgenError, match=msg):
        pick_section(_sequence(), **kw)
