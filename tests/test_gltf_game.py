"""The game-ready GLB: one material whose WebP atlas holds every Section's
baked set, compressed geometry (Draco, meshopt) or plain buffers, clean in the
Khronos glTF-Validator. Files are read back with an independent reader that
decodes Draco (DracoPy) and meshopt (meshoptimizer) itself.

Small assets: the real mesh builder on its synthetic simulation (3,000 nodes,
4 Sections, 128-texel textures), both topologies.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from glb_reader import Glb
from woodgen.errors import SpecError
from woodgen.export import atlas, gltf, texturing
from woodgen.export.gltf_codecs import DRACO_BITS
from woodgen.spec import Spec
from woodgen.tools.gltf_validator import find_node, validate_gltf_file

needs_node = pytest.mark.skipif(find_node() is None, reason="Node.js is not on PATH: the Khronos "
                                                           "glTF-Validator cannot run")
COMPRESSIONS = ("draco", "meshopt", "none")
#: (layout name, topology, write() keywords)
LAYOUTS = {"nodes": ("stable", {}), "nodes_varying": ("varying", {}),
           "morph": ("stable", {"mode": "morph"}), "age": ("stable", {"age": 1.2})}


def _look(result, meshes, spec):
    from woodgen.appearance.stage import look

    request = gltf.look_request(result, meshes, spec)
    for kw in ({"mode": "morph"}, {"age": 1.2}):
        request = request | gltf.look_request(result, meshes, spec, **kw)
    return look(result, meshes, spec, request)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from synthetic_simulation import synthetic_result
    from woodgen.mesh import build_meshes

    spec = Spec(nodes=3000, sections=4, years=2.0, seed=3, segments=64, texture_size=128)
    result = synthetic_result(spec)
    meshes = {t: build_meshes(result, spec, topology=t) for t in ("stable", "varying")}
    looks = {t: _look(result, m, spec) for t, m in meshes.items()}
    d = tmp_path_factory.mktemp("gltf_game")
    files = {}
    for name, (topo, kw) in LAYOUTS.items():
        for comp in COMPRESSIONS:
            files[name, comp] = d / f"{name}_{comp}.glb"
            gltf.write(meshes[topo], spec, files[name, comp], result=result, look=looks[topo],
                       compression=comp, **kw)
    return SimpleNamespace(spec=spec, result=result, meshes=meshes, looks=looks, files=files, dir=d)


def _section_prims(glb):
    """[(Section, primitive)] of every mesh node."""
    out = []
    for node in glb.doc["nodes"]:
        if "mesh" in node:
            sec = node.get("extras", {}).get("section")
            if sec is None:  # morph: one node, the last Section's set
                sec = node["extras"]["sections"][-1]
            out += [(sec, p) for p in glb.doc["meshes"][node["mesh"]]["primitives"]]
    return out


# validator ----------------------------------------------------------------------

@needs_node
@pytest.mark.parametrize("comp", COMPRESSIONS)
@pytest.mark.parametrize("name", LAYOUTS)
def test_validator_clean(built, name, comp):
    ok, problems = validate_gltf_file(built.files[name, comp])
    assert ok and problems == []


@pytest.mark.parametrize("comp", COMPRESSIONS)
@pytest.mark.parametrize("name", LAYOUTS)
def test_one_material_webp_and_extensions(built, name, comp):
    g = Glb(built.files[name, comp])
    assert len(g.doc["materials"]) == 1 and len(g.doc["images"]) == 3
    assert {p["material"] for _, p in _section_prims(g)} == {0}
    # compressed files quantise TANGENT (both) and TEXCOORD_0 (meshopt): KHR_mesh_quantization
    required = {"EXT_texture_webp"} | {"draco": {"KHR_draco_mesh_compression", "KHR_mesh_quantization"},
                                       "meshopt": {"EXT_meshopt_compression", "KHR_mesh_quantization"},
                                       "none": set()}[comp]
    assert set(g.doc["extensionsRequired"]) == required
    assert required <= set(g.doc["extensionsUsed"])
    w, h = g.doc["materials"][0]["extras"]["atlas"]["width"], g.doc["materials"][0]["extras"]["atlas"]["height"]
    for name_ in ("base_color", "metallic_roughness", "normal"):
        assert g.image(name_).shape == (h, w, 3)
    assert w <= gltf.MAX_ATLAS and h <= gltf.MAX_ATLAS
    assert w & (w - 1) == 0 and h & (h - 1) == 0


# atlas: tiles read back ----------------------------------------------------------

@pytest.mark.parametrize("name", ["nodes", "nodes_varying", "age"])
def test_atlas_tiles_hold_the_baked_sets(built, name):
    """Each tile's decoded WebP pixels are its Section's baked maps, within the codec's loss."""
    topo = LAYOUTS[name][0]
    g = Glb(built.files[name, "draco"])
    tiles = g.doc["materials"][0]["extras"]["atlas"]["tiles"]
    sets = {ts.section: ts for ts in built.looks[topo].textures.values()}
    written = {s for s, _ in _section_prims(g)}
    assert set(map(int, tiles)) == written
    atlas = {n: g.image(n).astype(float) for n in ("base_color", "metallic_roughness", "normal")}
    for sec, (x, y, size) in tiles.items():
        ts = next(t for t in built.looks[topo].textures.values()
                  if t.section == int(sec) and t.size == size)
        want = texturing.gltf_maps(ts)
        for n, img in atlas.items():
            got = img[y:y + size, x:x + size]
            err = np.abs(got - want[n].astype(float))
            assert err.mean() < 4.0, (sec, n, err.mean())  # 8-bit levels
            assert np.percentile(err, 99) < 40, (sec, n)
    assert sets  # the look held the sets


@pytest.mark.parametrize("comp", COMPRESSIONS)
@pytest.mark.parametrize("name", ["nodes", "nodes_varying", "morph", "age"])
def test_texcoords_inside_their_tile(built, name, comp):
    g = Glb(built.files[name, comp])
    atlas = g.doc["materials"][0]["extras"]["atlas"]
    W, H = atlas["width"], atlas["height"]
    step = 2.0 ** -DRACO_BITS["TEXCOORD_0"] if comp == "draco" else 1e-6
    for sec, prim in _section_prims(g):
        x, y, size = atlas["tiles"][str(sec)]
        uv = g.primitive(prim)["TEXCOORD_0"].astype(float)
        assert uv[:, 0].min() >= x / W - step and uv[:, 0].max() <= (x + size) / W + step
        assert uv[:, 1].min() >= y / H - step and uv[:, 1].max() <= (y + size) / H + step


def test_atlas_packing_rules():
    """The GLB's atlas (woodgen.export.atlas at gltf.MAX_ATLAS): aligned tiles, no
    overlap, and tiles that do not fit are shrunk earlier Sections first."""
    sizes = {k: 512 for k in range(24)} | {24: 2048}
    lay = atlas.pack(sizes, max_size=gltf.MAX_ATLAS)
    assert lay.width <= 4096 and lay.height <= 4096
    occupied = np.zeros((lay.height, lay.width), int)
    for k, (x, y, size) in lay.tiles.items():
        assert size == sizes[k] and x % size == 0 and y % size == 0  # aligned: mips stay apart
        occupied[y:y + size, x:x + size] += 1
    assert occupied.max() == 1
    # too big for 4096: the earlier Sections shrink first, the last keeps its size
    fit = atlas.fit_sizes({k: 1024 for k in range(24)} | {24: 4096}, keep=(24,), max_size=gltf.MAX_ATLAS)
    assert fit == {k: 512 for k in range(24)} | {24: 2048}  # 4x the others' edge, not all halved
    assert atlas.fit_sizes({0: 8192}, max_size=gltf.MAX_ATLAS) == {0: 4096}
    assert atlas.pack({0: 256}, max_size=gltf.MAX_ATLAS).tiles[0] == (0, 0, 256)


# geometry round trips ------------------------------------------------------------

def _area(p, f):
    return 0.5 * np.linalg.norm(np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]), axis=1).sum()


@pytest.mark.parametrize("name", ["nodes", "nodes_varying", "age"])
def test_draco_round_trip(built, name):
    """Decoded Draco positions are the mesh's within the quantisation step; same
    triangles (count, area), texcoords the plain file's within their step."""
    topo = LAYOUTS[name][0]
    g = Glb(built.files[name, "draco"])
    plain = Glb(built.files[name, "none"])
    meshes = {m.section: m for m in built.meshes[topo].meshes}
    lo = np.min([m.vertices.min(axis=0) for m in meshes.values()], axis=0)
    hi = np.max([m.vertices.max(axis=0) for m in meshes.values()], axis=0)
    step = float(np.max(hi - lo)) / (2 ** DRACO_BITS["POSITION"] - 1)
    for (sec, prim), (_, pprim) in zip(_section_prims(g), _section_prims(plain)):
        m, d = meshes[sec], g.primitive(prim)
        p, f = d["POSITION"].astype(float), d["indices"]
        assert len(f) == len(m.faces)
        dist, _ = cKDTree(m.vertices).query(p)
        assert dist.max() <= step  # every decoded point is a mesh point, quantised
        back, _ = cKDTree(p).query(m.vertices)
        assert back.max() <= step
        assert _area(p, f) == pytest.approx(_area(m.vertices, m.faces), rel=1e-3)
        n = d["NORMAL"]
        assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=0.02)
        a = g.doc["accessors"][prim["attributes"]["POSITION"]]
        assert np.allclose(a["min"], p.min(axis=0)) and np.allclose(a["max"], p.max(axis=0))
        # the plain file's texcoords at the same points (matched by position and normal)
        pp = plain.primitive(pprim)
        key = np.hstack([pp["POSITION"], pp["NORMAL"] * 1e-3])
        _, j = cKDTree(key).query(np.hstack([p, n * 1e-3]))
        uv_err = np.abs(d["TEXCOORD_0"] - pp["TEXCOORD_0"][j]).max(axis=1)
        assert np.median(uv_err) < 2.0 ** -DRACO_BITS["TEXCOORD_0"]


def test_draco_morph_keeps_vertex_order(built):
    g = Glb(built.files["morph", "draco"])
    base = built.meshes["stable"].meshes[0]
    (_, prim), = _section_prims(g)
    d = g.primitive(prim)
    np.testing.assert_array_equal(d["indices"], base.faces)
    step = 0.5 * float(np.ptp(np.vstack([m.vertices for m in built.meshes["stable"].meshes]), axis=0).max()) \
        / (2 ** DRACO_BITS["POSITION"] - 1)
    assert np.abs(d["POSITION"] - base.vertices).max() <= step * 1.01
    # base + target = each Section's points (deltas against the decoded base, as
    # normalized shorts: 1/32767 m)
    for m, t in zip(built.meshes["stable"].meshes[1:], prim["targets"]):
        assert g.doc["accessors"][t["POSITION"]]["componentType"] == 5122
        np.testing.assert_allclose(d["POSITION"] + g.acc(t["POSITION"]), m.vertices,
                                   atol=0.5 / 32767 + 2e-6, rtol=0)
        n = d["NORMAL"] + g.acc(t["NORMAL"])
        want = m.normals / np.linalg.norm(m.normals, axis=1)[:, None]
        assert np.percentile(np.abs(n - want), 99) < 0.02


def _rotated(f):
    """Triangles rotated to start at their smallest index (winding kept)."""
    f = np.asarray(f).reshape(-1, 3)
    k = np.argmin(f, axis=1)
    return np.stack([f[np.arange(len(f)), (k + i) % 3] for i in range(3)], axis=1)


@pytest.mark.parametrize("name", ["nodes", "nodes_varying", "morph", "age"])
def test_meshopt_round_trip(built, name):
    """meshopt-decoded data equal the plain file's: indices exactly (the codec is
    lossless; triangles may be rotated), POSITION (normalized shorts), NORMAL,
    TEXCOORD_0, TANGENT and the morph deltas within their quantisation."""
    g, plain = Glb(built.files[name, "meshopt"]), Glb(built.files[name, "none"])
    compressed = [v for v in g.doc["bufferViews"] if "extensions" in v]
    assert compressed and all(v["buffer"] == 1 for v in compressed)
    assert g.doc["buffers"][1]["extensions"]["EXT_meshopt_compression"]["fallback"] is True
    tol = {"TEXCOORD_0": 0.5 / 65535 + 1e-7, "TANGENT": 0.5 / 127 + 1e-6, "NORMAL": 0.5 / 127 + 1e-6,
           "POSITION": 0.5 / 32767 + 1e-7}
    for (_, prim), (_, pprim) in zip(_section_prims(g), _section_prims(plain)):
        d, p = g.primitive(prim), plain.primitive(pprim)
        assert set(d) == set(p)
        # the index codec keeps each triangle and its winding but may rotate it
        d["indices"], p["indices"] = _rotated(d["indices"]), _rotated(p["indices"])
        for k in d:
            if k in tol:
                np.testing.assert_allclose(d[k], p[k], atol=tol[k], rtol=0)
            else:
                np.testing.assert_array_equal(d[k], p[k])
        # morph deltas quantised: positions to 1/32767 m, normals to 1/127
        for t, pt in zip(prim.get("targets", []), pprim.get("targets", [])):
            np.testing.assert_allclose(d["POSITION"] + g.acc(t["POSITION"]),
                                       p["POSITION"] + plain.acc(pt["POSITION"]),
                                       atol=1.0 / 32767 + 1e-6, rtol=0)
            # against the quantised base: base + delta within a step of the plain file's
            np.testing.assert_allclose(d["NORMAL"] + g.acc(t["NORMAL"]), p["NORMAL"] + plain.acc(pt["NORMAL"]),
                                       atol=1.0 / 127 + 1e-6, rtol=0)


# sizes and determinism -----------------------------------------------------------

def _geometry_bytes(g):
    """Bytes of the BIN chunk that are not images."""
    images = sum(g.doc["bufferViews"][im["bufferView"]]["byteLength"] for im in g.doc["images"])
    return len(g.bin) - images


@pytest.mark.parametrize("name", ["nodes", "nodes_varying", "morph"])
def test_compression_sizes(built, name):
    plain = _geometry_bytes(Glb(built.files[name, "none"]))
    draco = _geometry_bytes(Glb(built.files[name, "draco"]))
    meshopt = _geometry_bytes(Glb(built.files[name, "meshopt"]))
    assert meshopt < 0.9 * plain
    # morph targets are not in the Draco bitstream (they refer to the vertex
    # order): position deltas as shorts (8 bytes a vertex against 12); normal
    # deltas stay float where a normal turns by over 90 degrees (crack mouths)
    assert draco < (0.75 if name == "morph" else 0.3) * plain


def test_smaller_than_the_png_per_section_glb(built):
    """The atlas' WebP images against the sets as PNG, one per Section and map."""
    g = Glb(built.files["nodes", "draco"])
    webp = sum(g.doc["bufferViews"][im["bufferView"]]["byteLength"] for im in g.doc["images"])
    from woodgen.appearance.textures import png_bytes

    sets = [ts for ts in built.looks["stable"].textures.values()
            if str(ts.section) in g.doc["materials"][0]["extras"]["atlas"]["tiles"]
            and ts.size == g.doc["materials"][0]["extras"]["atlas"]["tiles"][str(ts.section)][2]]
    png = sum(len(png_bytes(a)) for ts in sets for a in texturing.gltf_maps(ts).values())
    assert webp < 0.5 * png


@pytest.mark.parametrize("comp", COMPRESSIONS)
def test_byte_identical_rerun(built, comp, tmp_path):
    topo, kw = LAYOUTS["nodes"]
    again = tmp_path / "again.glb"
    gltf.write(built.meshes[topo], built.spec, again, result=built.result, look=built.looks[topo],
               compression=comp, **kw)
    assert again.read_bytes() == built.files["nodes", comp].read_bytes()


def test_compression_option_checked():
    with pytest.raises(SpecError, match="gltf_compression must be one of draco, meshopt, none"):
        Spec(gltf_compression="zip")
    assert Spec().gltf_compression == "draco"


def test_cli_compression_flag_refused_in_one_line(tmp_path, capsys):
    from woodgen_cli.main import main

    assert main(["generate", "--gltf-compression", "zip", "-q", "-o", str(tmp_path / "a.glb")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gltf_compression must be one of draco, meshopt, none" in err[0]
    assert not list(tmp_path.iterdir())


def test_missing_codec_refused_before_the_run(tmp_path, capsys, monkeypatch):
    """Without meshoptimizer, --gltf-compression meshopt fails in one line before any work."""
    import sys

    from woodgen_cli.main import main

    monkeypatch.setitem(sys.modules, "meshoptimizer", None)  # import raises ImportError
    out = tmp_path / "a.glb"
    assert main(["generate", "--gltf-compression", "meshopt", "-q", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "meshoptimizer" in err[0] and "--gltf-compression" in err[0]
    assert not out.exists()
