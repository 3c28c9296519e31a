"""The production asset (issue 27) over a sweep of real runs, not only the
default log: for each species, size, age and seed, the default outputs (stable
topology, Section atlas, one-material WebP/Draco GLB) are clean in every
validator and have the shape the issue asks for."""

from __future__ import annotations

import json
import struct

import pytest

from test_usd_validators import EXPECTED_WARNINGS, _warning_key
from woodgen import generate
from woodgen.spec import Spec
from woodgen.tools.gltf_validator import find_node, validate_gltf_file
from woodgen.tools.validate import check_file

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402

#: (species, diameter m, length m, years, seed): the issue's white oak and
#: spruce cases, a long old sugi and a thin young hinoki
CASES = [("white_oak", 0.45, 1.5, 8.0, 21), ("norway_spruce", 0.32, 1.2, 4.0, 7),
         ("sugi", 0.5, 2.5, 10.0, 3), ("hinoki", 0.15, 0.5, 1.0, 5)]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"{c[0]}-{c[1]}m-{c[2]}m-{c[3]:g}y-s{c[4]}")
def asset(request, tmp_path_factory):
    species, d, length, years, seed = request.param
    spec = Spec(species=species, diameter=d, length=length, years=years, seed=seed, nodes=3000,
                sections=4, texture_size=128)
    folder = tmp_path_factory.mktemp(species)
    usd, glb = folder / "a.usdc", folder / "a.glb"
    generate(spec, [usd, glb])
    return spec, usd, glb


def test_usd_clean_in_both_validators(asset):
    _, usd, _ = asset
    report = check_file(usd, omniverse=True)
    assert report.problems == [], report.problems
    unexplained = [w for w in report.warnings if _warning_key(w.split("] ")[-1]) not in EXPECTED_WARNINGS]
    assert unexplained == [], unexplained


def test_usd_stable_topology_and_one_atlas(asset):
    """One point count and one face list at every time sample; the textures are
    one ordinary file per map (no UDIM)."""
    spec, usd, _ = asset
    stage = Usd.Stage.Open(str(usd))
    mesh = UsdGeom.Mesh(stage.GetDefaultPrim().GetChild("geo").GetChild("log"))
    assert not mesh.GetFaceVertexIndicesAttr().GetTimeSamples()  # one face list
    times = mesh.GetPointsAttr().GetTimeSamples()
    assert len(times) == spec.sections + 1
    counts = {len(mesh.GetPointsAttr().Get(t)) for t in times}
    assert len(counts) == 1
    files = sorted(p.name for p in (usd.parent / "a_textures").iterdir())
    assert files == ["atlas_base_color.png", "atlas_normal.png", "atlas_roughness.png"]


@pytest.mark.skipif(find_node() is None, reason="Node.js is not on PATH: the Khronos glTF-Validator cannot run")
def test_glb_clean_one_material_webp(asset):
    _, _, glb = asset
    ok, problems = validate_gltf_file(glb)
    assert ok and problems == [], problems
    data = glb.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + n])
    assert len(doc["materials"]) == 1 and len(doc["images"]) == 3
    assert {im["mimeType"] for im in doc["images"]} == {"image/webp"}
    assert {"EXT_texture_webp", "KHR_draco_mesh_compression"} <= set(doc["extensionsRequired"])
    # every Section node draws the one material
    assert {p["material"] for m in doc["meshes"] for p in m["primitives"]} == {0}
