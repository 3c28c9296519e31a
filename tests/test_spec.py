"""Spec validation: one place, one clear error per bad value."""

import json

import pytest

from woodgen import Spec, SpecError, WoodgenError, load_preset


def test_defaults_and_roundtrip():
    s = Spec()
    assert (s.species, s.diameter, s.length, s.years) == ("hinoki", 0.3, 1.0, 5.0)
    assert Spec.from_mapping(json.loads(s.to_json())) == s
    assert s.input_hash() == Spec().input_hash()
    assert s.input_hash() != s.replace(seed=2).input_hash()


@pytest.mark.parametrize("kwargs, message", [
    ({"diameter": -0.1}, "diameter"),
    ({"diameter": 0}, "diameter"),
    ({"diameter": 3.5}, "diameter"),
    ({"years": -1}, "years"),
    ({"nodes": 10}, "nodes"),
    ({"nodes": 5_000_000}, "nodes"),
    ({"species": "teak"}, "unknown species"),
    ({"schedule": "fast"}, "schedule"),
    ({"climate": "mars"}, "climate"),
    ({"up_axis": "X"}, "up_axis"),
    ({"topology": "wobbly"}, "topology"),
    ({"ring_boundary_strength": 0}, "ring_boundary_strength"),
    ({"age_variants": (1.0, 9.0)}, "age variant"),
    ({"diameter": float("nan")}, "finite"),
    ({"frames_per_section": 0}, "frames_per_section"),
    ({"frames_per_section": 1001}, "frames_per_section"),
    ({"frames_per_section": 2.5}, "frames_per_section"),
    ({"frames_per_section": True}, "frames_per_section"),
    ({"texture_size": 1000}, "texture_size must be a power of two from 64 to 8192"),
    ({"texture_size": 32}, "texture_size"),
    ({"texture_size": 16384}, "texture_size"),
    ({"texture_size": 2048.0}, "texture_size"),
])
def test_bad_values(kwargs, message):
    with pytest.raises(WoodgenError, match=message):
        Spec(**kwargs)


def test_from_mapping_types():
    with pytest.raises(SpecError, match="unknown parameter"):
        Spec.from_mapping({"diamter": 0.3})
    with pytest.raises(SpecError, match="'nodes' has a bad value"):
        Spec.from_mapping({"nodes": "many"})
    with pytest.raises(SpecError, match="'sections' has a bad value"):
        Spec.from_mapping({"sections": 2.5})
    assert Spec.from_mapping({"age_variants": "0,1,5"}).age_variants == (0.0, 1.0, 5.0)


def test_preset_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('species = "hinoki"\ndiameter = 0.3\nyears = [\n')
    with pytest.raises(SpecError, match=r"malformed TOML.*line"):
        load_preset(bad)
    with pytest.raises(SpecError, match="not found"):
        load_preset(tmp_path / "missing.toml")
    good = tmp_path / "good.toml"
    good.write_text('species = "sugi"\ndiameter = 0.25\n')
    s = load_preset(good, diameter=0.4)
    assert (s.species, s.diameter) == ("sugi", 0.4)


def test_climate_and_overrides():
    s = Spec(climate="constant", emc=0.12)
    assert s.climate_emc == (0.12, 0.0)
    sp = Spec(species_overrides={"shrinkage_tangential": 0.05}).resolved_species()
    assert sp.shrinkage_tangential == 0.05
    with pytest.raises(SpecError, match="species override"):
        Spec(species_overrides={"colour": 1.0})


def test_playback_and_texture_options():
    s = Spec()
    assert s.frames_per_section == 12 and s.texture_size == 2048
    d = s.to_dict()
    assert d["frames_per_section"] == 12 and d["texture_size"] == 2048
    t = s.replace(texture_size=1024, frames_per_section=24)
    assert Spec.from_mapping(json.loads(t.to_json())) == t
    assert t.input_hash() != s.input_hash()
    assert s.replace(texture_size=4096).input_hash() != s.input_hash()
    assert Spec.from_mapping({"texture_size": 64.0}).texture_size == 64  # TOML/JSON numbers
    for size in (64, 128, 256, 512, 1024, 2048, 4096, 8192):
        assert Spec(texture_size=size).texture_size == size
    with pytest.raises(SpecError) as exc:
        Spec.from_mapping({"texture_size": 100})
    assert "\n" not in str(exc.value)


def test_import_is_light_and_the_schema_still_registers():
    """`import woodgen` loads none of numba, pyamg, scipy or pxr (the CLI's species,
    --help and usage errors stay fast); the USD schema is still known to pxr when
    pxr loads afterwards, and the lazy names resolve."""
    import subprocess
    import sys

    code = (
        "import sys, woodgen\n"
        "heavy = [m for m in ('numba', 'pyamg', 'scipy', 'pxr', 'manifold3d') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "from pxr import Usd\n"
        "assert Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('WoodgenAgingAPI') is not None\n"
        "from woodgen.simulation import simulate\n"
        "assert woodgen.simulate is simulate and callable(woodgen.generate) and callable(woodgen.build_meshes)\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
    # pxr loaded first: registered on import
    code2 = ("from pxr import Usd\nimport woodgen\n"
             "assert Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('WoodgenAgingAPI') is not None\n")
    out = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
