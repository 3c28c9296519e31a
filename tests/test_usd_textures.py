"""Textures in the USD asset: the UsdPreviewSurface network, the Section atlas
of the animated asset (one tile per Section, st moved into its tile), full-size
sets of static assets and age variants, and the validator's view of a missing
atlas image."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from woodgen.export.texturing import atlas_layout
from woodgen.pipeline import generate
from woodgen.spec import Spec
from woodgen.tools.validate import validate_file

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom, UsdShade  # noqa: E402

SPEC = Spec(nodes=2000, sections=3, years=3.0, segments=64, texture_size=512, age_variants=(1.0,))


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    d = tmp_path_factory.mktemp("usdtex")
    anim = generate(SPEC, [d / "log.usdc"])
    static = generate(SPEC, [d / "old.usda"], age=3.0)
    return d, anim, static


def _network(stage):
    root = stage.GetDefaultPrim().GetPath()
    mat = UsdShade.Material(stage.GetPrimAtPath(root.AppendPath("mtl/wood")))
    surf = UsdShade.Shader(stage.GetPrimAtPath(root.AppendPath("mtl/wood/PreviewSurface")))
    return root, mat, surf


@pytest.mark.slow
def test_preview_surface_reads_the_three_maps(written):
    d, _, _ = written
    stage = Usd.Stage.Open(str(d / "log.usdc"))
    root, mat, surf = _network(stage)
    assert surf.GetIdAttr().Get() == "UsdPreviewSurface"
    want = {"diffuseColor": ("baseColorTexture", "rgb", "sRGB"),
            "roughness": ("roughnessTexture", "r", "raw"),
            "normal": ("normalTexture", "rgb", "raw")}
    for inp, (node, out, cs) in want.items():
        src = surf.GetInput(inp).GetConnectedSources()[0][0]
        assert src.source.GetPath().name == node and src.sourceName == out
        tex = UsdShade.Shader(src.source.GetPrim())
        assert tex.GetIdAttr().Get() == "UsdUVTexture"
        assert tex.GetInput("sourceColorSpace").Get() == cs
        st = tex.GetInput("st").GetConnectedSources()[0][0].source
        reader = UsdShade.Shader(st.GetPrim())
        assert reader.GetIdAttr().Get() == "UsdPrimvarReader_float2"
        assert reader.GetInput("varname").Get() == "st"
    ntex = UsdShade.Shader(stage.GetPrimAtPath(root.AppendPath("mtl/wood/normalTexture")))
    assert tuple(ntex.GetInput("scale").Get()) == (2, 2, 2, 1)
    assert tuple(ntex.GetInput("bias").Get()) == (-1, -1, -1, 0)


def test_animated_asset_has_one_atlas_tile_per_section(written):
    d, anim, _ = written
    stage = Usd.Stage.Open(str(d / "log.usdc"))
    root, _, _ = _network(stage)
    base = UsdShade.Shader(stage.GetPrimAtPath(root.AppendPath("mtl/wood/baseColorTexture")))
    path = base.GetInput("file").Get().path
    assert path == "./log_textures/atlas_base_color.png"
    assert not base.GetInput("file").GetAttr().GetTimeSamples()  # no time-sampled asset paths
    n = SPEC.sections + 1
    # the last Section at full size, the others at half (at least 256)
    layout = atlas_layout([(k, 512 if k == n - 1 else 256) for k in range(n)])
    assert (layout.width, layout.height) == (1024, 512)  # 512^2 + 3 x 256^2 in power-of-two sides
    for name in ("base_color", "roughness", "normal"):
        with Image.open(d / "log_textures" / f"atlas_{name}.png") as im:
            assert im.size == (layout.width, layout.height)
            assert im.mode == ("L" if name == "roughness" else "RGB")
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(root.AppendPath("geo/log")))
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    fps = SPEC.frames_per_section
    for k in range(n):
        vals = np.asarray(st.Get(Usd.TimeCode(k * fps)))
        x, y, size = layout.tiles[k]
        # inside the Section's tile (st's v is up, the tile's y is down from the top row)
        assert np.all(vals[:, 0] * layout.width > x) and np.all(vals[:, 0] * layout.width < x + size)
        vy = (1 - vals[:, 1]) * layout.height
        assert np.all(vy > y) and np.all(vy < y + size)
    listed = {o["path"] for o in anim["outputs"]}
    assert str(d / "log_textures" / "atlas_normal.png") in listed
    assert sorted(p.name for p in (d / "log_textures").iterdir()) == [  # plus the age variant's set
        "atlas_base_color.png", "atlas_normal.png", "atlas_roughness.png"] + [
        f"s001_512_{m}.png" for m in ("base_color", "normal", "roughness")]


def test_age_variant_and_static_asset_carry_their_own_textures(written):
    d, _, static = written
    stage = Usd.Stage.Open(str(d / "log.usdc"))
    root, _, _ = _network(stage)
    vset = stage.GetDefaultPrim().GetVariantSets().GetVariantSet("age")
    vset.SetVariantSelection("years_1")
    base = UsdShade.Shader(stage.GetPrimAtPath(root.AppendPath("mtl/wood/baseColorTexture")))
    path = base.GetInput("file").Get().path
    assert path.startswith("./log_textures/s001_512_") and "atlas" not in path
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(root.AppendPath("geo/log")))
    st = np.asarray(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st").Get())
    assert st.min() > 0 and st.max() < 1  # the set's own [0, 1] square
    assert (d / path[2:]).is_file()
    old = Usd.Stage.Open(str(d / "old.usda"))
    root, _, _ = _network(old)
    base = UsdShade.Shader(old.GetPrimAtPath(root.AppendPath("mtl/wood/baseColorTexture")))
    assert base.GetInput("file").Get().path == f"./old_textures/s{SPEC.sections:03d}_512_base_color.png"
    # the chosen age and the spec's age variant (1 year), full size each, nothing else
    assert sorted(p.name for p in (d / "old_textures").iterdir()) == [
        f"s{k:03d}_512_{m}.png" for k in (1, 3) for m in ("base_color", "normal", "roughness")]
    assert len(static["outputs"]) == 1 + 6


def test_validator_accepts_the_atlas_and_reports_a_missing_one(written):
    d, _, _ = written
    assert validate_file(d / "log.usdc") == []
    assert validate_file(d / "old.usda") == []
    image = d / "log_textures" / "atlas_roughness.png"
    data = image.read_bytes()
    image.unlink()
    try:
        problems = validate_file(d / "log.usdc")
    finally:
        image.write_bytes(data)
    # pxr's own validators name the file (nothing of theirs is filtered out)
    assert any("atlas_roughness.png" in p and p.startswith("UsdValidation") for p in problems), problems
