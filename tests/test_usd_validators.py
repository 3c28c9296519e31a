"""Every kind of USD output through every registered ``pxr.UsdValidation``
validator and NVIDIA's Omniverse Asset Validator (``woodgen validate`` runs
both and drops nothing), the Section atlas read back, and the atlas layout.

One small synthetic run (the real lattice, hand-made checks: it bakes real
textures) at 64-128 px textures is shared by the module."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from woodgen.appearance.stage import look
from woodgen.export import atlas, texturing, usd
from woodgen.mesh.builder import build_meshes
from woodgen.spec import Spec
from woodgen.tools.validate import check_file

from synthetic_simulation import synthetic_result

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom, UsdShade  # noqa: E402

BASE = Spec(nodes=3000, sections=3, years=2.0, seed=4, segments=48, crack_detail=16, texture_size=128)
#: file name -> (spec overrides, write() keywords): every kind of output
KINDS = {
    "default.usd": ({}, {}),
    "varying.usda": ({"topology": "varying"}, {}),
    "age.usda": ({}, {"age": 1.0}),
    "agevars.usdc": ({"age_variants": (0.5, 2.0)}, {}),
    "agevars_varying.usda": ({"topology": "varying", "age_variants": (1.0,)}, {}),
    "payload.usda": ({"layout": "payload"}, {}),
    "package.usdz": ({"age_variants": (1.0,)}, {}),
    "package_varying_payload.usdz": ({"topology": "varying", "layout": "payload"}, {}),
    "zup.usda": ({"up_axis": "Z"}, {}),
    "cm.usdc": ({"meters_per_unit": 0.01, "texture_size": 64}, {}),
}
#: The warnings that stay, and why they are right (woodgen.export.usd, "Validators"):
#: the Omniverse validator's storage advice that values repeat at the earliest
#: time. normals and displayColor keep one value per split vertex so that one
#: index array serves every Section (per-Section indices would add 3 ints a
#: triangle a Section); radiusNorm and ringPhase are nearly all distinct floats,
#: which indices would make larger, not smaller.
EXPECTED_WARNINGS = {("IndexedPrimvarChecker", f"primvars:{n} contains repeated values that can be indexed.")
                     for n in ("normals", "displayColor", "radiusNorm", "ringPhase")}


@pytest.fixture(scope="module")
def run():
    return synthetic_result(BASE, n_cracks=3)


@pytest.fixture(scope="module")
def written(run, tmp_path_factory):
    d = tmp_path_factory.mktemp("validators")
    meshes = {}
    out = {}
    for name, (over, kw) in KINDS.items():
        spec = BASE.replace(**over)
        key = (spec.topology,)
        if key not in meshes:
            meshes[key] = build_meshes(run, spec)
        m = meshes[key]
        lk = look(run, m, spec, usd.look_request(run, m, spec, **kw))
        usd.write(m, spec, d / name, result=run, look=lk, **kw)
        out[name] = (d / name, spec, m, lk)
    return out


def _warning_key(line: str):
    # "Omniverse WARNING <Rule>: <message> (at <site>)"
    head, _, rest = line.partition(": ")
    return head.split()[-1], rest.split(" (at ")[0]


@pytest.mark.parametrize("name", list(KINDS))
def test_validators_accept_every_kind_of_output(written, name):
    path = written[name][0]
    report = check_file(path, omniverse=True)
    assert report.problems == [], report.problems
    unexplained = [w for w in report.warnings if _warning_key(w.split("] ")[-1]) not in EXPECTED_WARNINGS]
    assert unexplained == [], unexplained


def test_validate_hides_a_udim_path(written, tmp_path):
    """A <UDIM> normal map (what the animated asset used to carry) is an error of
    pxr's NormalMapTextureValidator, and woodgen validate shows it."""
    src = written["varying.usda"][0]
    dst = tmp_path / src.name
    dst.write_text(src.read_text())
    for f in (src.parent / "varying_textures").iterdir():
        (tmp_path / "varying_textures").mkdir(exist_ok=True)
        (tmp_path / "varying_textures" / f.name).write_bytes(f.read_bytes())
    stage = Usd.Stage.Open(str(dst))
    node = stage.GetDefaultPrim().GetPath().AppendPath("mtl/wood/normalTexture")
    vset = stage.GetDefaultPrim().GetVariantSets().GetVariantSet("age")
    with vset.GetVariantEditContext():
        stage.GetPrimAtPath(node).GetAttribute("inputs:file").Set(Sdf.AssetPath("./varying_textures/normal.<UDIM>.png"))
    stage.GetRootLayer().Save()
    problems = check_file(dst).problems
    assert any("NormalMapTextureValidator" in p and "<UDIM>" in p for p in problems), problems


def test_default_time_mesh_is_one_section(written):
    """Stable: the default-time mesh is the last Section; varying: the first (the
    earliest sample), so default and earliest-time readers agree on the topology."""
    for name, want in (("default.usd", -1), ("varying.usda", 0)):
        path, spec, meshes, _ = written[name]
        stage = Usd.Stage.Open(str(path))
        mesh = UsdGeom.Mesh(stage.GetDefaultPrim().GetChild("geo").GetChild("log"))
        idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get())
        pts = np.asarray(mesh.GetPointsAttr().Get())
        wv, wf = meshes.meshes[want].welded()
        np.testing.assert_array_equal(idx, wf.ravel())
        np.testing.assert_allclose(pts, wv, atol=2e-7)
        normals = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("normals")
        assert len(normals.GetIndices()) == len(idx)  # faceVarying over the default-time faces
        early = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(Usd.TimeCode.EarliestTime()))
        if name == "varying.usda":
            np.testing.assert_array_equal(early, idx)


@pytest.mark.parametrize("name", ["default.usd", "varying.usda", "zup.usda"])
def test_atlas_tiles_read_back(written, name):
    """Each Section's st samples lie in its tile and the tile's pixels are the
    Section's own baked set."""
    path, spec, meshes, lk = written[name]
    n = len(meshes.meshes)
    keys = sorted(texturing.texture_plan(n, range(n), spec, static=False, atlas=True).items())
    layout = texturing.atlas_layout(keys)
    stage = Usd.Stage.Open(str(path))
    root = stage.GetDefaultPrim().GetPath()
    for node, m in (("baseColorTexture", "base_color"), ("roughnessTexture", "roughness"),
                    ("normalTexture", "normal")):
        rel = UsdShade.Shader(stage.GetPrimAtPath(root.AppendPath(f"mtl/wood/{node}"))).GetInput("file").Get().path
        assert rel == f"./{path.stem}_textures/atlas_{m}.png"
        img = np.asarray(Image.open(path.parent / rel))
        assert img.shape[:2] == (layout.height, layout.width)
        for k, size in keys:
            np.testing.assert_array_equal(atlas.tile_of(layout, img, k), getattr(lk.textures[(k, size)], m))
    st = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath(root.AppendPath("geo/log"))).GetPrimvar("st")
    for k, mesh in enumerate(meshes.meshes):
        vals = np.asarray(st.Get(Usd.TimeCode(mesh.section * spec.frames_per_section)), np.float64)
        x, y, s = layout.tiles[k]
        px = vals[:, 0] * layout.width
        py = (1 - vals[:, 1]) * layout.height  # st's v is up; rows count from the top
        assert px.min() > x and px.max() < x + s and py.min() > y and py.max() < y + s
        # and it is the Section's own UV atlas, scaled into the tile
        want = layout.to_atlas(k, layout.quantize(mesh.uv)).astype(np.float64)
        assert set(map(tuple, vals)) == set(map(tuple, want))
        assert len(set(map(tuple, vals))) == len(vals)  # distinct (float32 rounding merges none)
        assert np.abs(layout.quantize(mesh.uv) - mesh.uv).max() < 1e-5


# layout, without files ------------------------------------------------------


def _mip(img: np.ndarray, level: int) -> np.ndarray:
    """Box-filtered mip level (what GPUs and Blender's mipmaps do on power-of-two images)."""
    a = img.astype(np.float64)
    for _ in range(level):
        a = (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2]) / 4
    return a


@pytest.mark.parametrize("n,full,small", [(1, 128, 128), (2, 256, 128), (5, 128, 128), (9, 512, 256),
                                          (25, 2048, 1024), (61, 2048, 1024), (121, 4096, 2048),
                                          (25, 8192, 4096)])
def test_layout_packs_aligned_tiles(n, full, small):
    sizes = atlas.fit_sizes({k: full if k == n - 1 else small for k in range(n)}, keep=(n - 1,))
    layout = atlas.pack(sizes)
    assert layout.width <= atlas.MAX_SIZE and layout.height <= atlas.MAX_SIZE
    assert layout.width & (layout.width - 1) == 0 and layout.height & (layout.height - 1) == 0
    assert layout.width in (layout.height, 2 * layout.height)
    # the last Section keeps the largest tile
    assert sizes[n - 1] == max(sizes.values())
    cover = np.zeros((layout.height // 64, layout.width // 64), np.int32)
    for k, (x, y, s) in layout.tiles.items():
        assert s == sizes[k] and x % s == 0 and y % s == 0  # aligned: mips never mix tiles
        assert 0 <= x and x + s <= layout.width and 0 <= y and y + s <= layout.height
        cover[y // 64:(y + s) // 64, x // 64:(x + s) // 64] += 1
    assert cover.max() == 1  # no overlap
    # no more than twice the tiles' area (power-of-two sides)
    assert layout.width * layout.height < 2 * sum(s * s for s in sizes.values()) + 1


def test_default_asset_layout():
    """The default asset (24 Sections + the green log, 2048 px): 2048 + 24 x 1024
    tiles in one 8192 x 4096 atlas, the last Section at the top left."""
    spec = Spec()
    n = spec.sections + 1
    plan = texturing.texture_plan(n, range(n), spec, static=False, atlas=True)
    layout = texturing.atlas_layout(plan.items())
    assert (layout.width, layout.height) == (8192, 4096)
    assert layout.tiles[n - 1] == (0, 0, 2048) and all(layout.tiles[k][2] == 1024 for k in range(n - 1))
    # st on the layout's grid: every tile's transform is exact in float32, so
    # distinct coordinates stay distinct (the Omniverse validator's "repeated
    # values" advice on st) and invert back bit for bit
    uv = np.unique(layout.quantize(np.random.default_rng(3).random((100_000, 2))), axis=0)
    assert layout.uv_bits() == 21
    for k in (0, n // 2, n - 1):
        t = layout.to_atlas(k, uv)
        assert len(np.unique(t, axis=0)) == len(uv)
        scale, offset = layout.uv_transform(k)
        np.testing.assert_array_equal((t.astype(np.float64) - offset) / scale, uv)


def test_compose_and_mipmaps_do_not_bleed():
    rng = np.random.default_rng(7)
    sizes = {0: 16, 1: 16, 2: 16, 3: 64, 4: 32}
    layout = atlas.pack(sizes)
    images = {k: rng.integers(0, 256, (s, s, 3), dtype=np.uint8) for k, s in sizes.items()}
    img = atlas.compose(layout, images, fill=(128, 128, 255))
    for k, s in sizes.items():
        np.testing.assert_array_equal(atlas.tile_of(layout, img, k), images[k])
        x, y, _ = layout.tiles[k]
        for level in range(int(np.log2(s)) + 1):
            f = 2 ** level
            np.testing.assert_allclose(_mip(img, level)[y // f:(y + s) // f, x // f:(x + s) // f],
                                       _mip(images[k], level))
    # the uncovered pixels hold the fill
    covered = np.zeros(img.shape[:2], bool)
    for x, y, s in layout.tiles.values():
        covered[y:y + s, x:x + s] = True
    assert (img[~covered] == (128, 128, 255)).all()
    # uv into the tile: v up (USD st) and v down (glTF) name the same pixels
    uv = rng.random((50, 2))
    for k, (x, y, s) in layout.tiles.items():
        up, down = layout.to_atlas(k, uv), layout.to_atlas(k, np.c_[uv[:, 0], 1 - uv[:, 1]], v_up=False)
        np.testing.assert_allclose(up[:, 1], 1 - down[:, 1], atol=1e-6)
        np.testing.assert_allclose((1 - up[:, 1]) * layout.height, y + (1 - uv[:, 1]) * s, atol=1e-3)


def test_bad_layouts_are_refused():
    with pytest.raises(ValueError):
        atlas.pack({0: 100})
    with pytest.raises(ValueError):
        atlas.pack({0: 8192, 1: 8192, 2: 8192})
    with pytest.raises(ValueError):
        atlas.pack({})
    with pytest.raises(ValueError):
        atlas.compose(atlas.pack({0: 4}), {0: np.zeros((8, 8), np.uint8)})


def test_stable_topology_is_the_default():
    assert Spec().topology == "stable"
