"""The woodgen USD schema: committed files match usdGenSchema's output, and the
plugin is registered by `import woodgen` before any stage is opened."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import woodgen
from woodgen import schema

SRC = Path(__file__).resolve().parent.parent / "usd_schemas"


def _plug_types(path: Path) -> dict:
    text = path.read_text()
    body = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))
    return json.loads(body)["Plugins"][0]["Info"]["Types"]


def _gen(dst: Path, seed_pluginfo: bool) -> subprocess.CompletedProcess:
    dst.mkdir()
    shutil.copy(SRC / "schema.usda", dst / "schema.usda")
    if seed_pluginfo:
        shutil.copy(SRC / "plugInfo.json", dst / "plugInfo.json")
    return subprocess.run([sys.executable, "-m", "pxr.Usd.usdGenSchema", "-q",
                           str(dst / "schema.usda"), str(dst)],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    pytest.importorskip("jinja2")
    d = tmp_path_factory.mktemp("gen")
    fresh = _gen(d / "fresh", seed_pluginfo=False)
    seeded = _gen(d / "seeded", seed_pluginfo=True)
    assert fresh.returncode == 0, fresh.stderr
    assert seeded.returncode == 0, seeded.stderr
    return d


def test_generated_schema_is_committed_output(generated):
    for sub in ("fresh", "seeded"):
        assert (generated / sub / "generatedSchema.usda").read_bytes() == \
            (SRC / "generatedSchema.usda").read_bytes(), sub


def test_pluginfo_types_match_and_paths_filled(generated):
    # A fresh run leaves @PLUG_INFO_*@ placeholders (a codeless schema has no build
    # step to fill them); the committed file fills them and keeps usdGenSchema's types.
    assert _plug_types(generated / "fresh" / "plugInfo.json") == _plug_types(SRC / "plugInfo.json")
    # regenerating over the committed plugInfo.json leaves it unchanged
    assert (generated / "seeded" / "plugInfo.json").read_bytes() == (SRC / "plugInfo.json").read_bytes()
    committed = (SRC / "plugInfo.json").read_text()
    assert "@PLUG_INFO" not in committed
    assert '"LibraryPath": ""' in committed and '"Root": "."' in committed


def test_schema_attributes_match_module_table():
    from pxr import Sdf, Usd

    assert schema.is_registered()
    defn = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(schema.API_NAME)
    names = sorted(n for n in defn.GetPropertyNames() if n.startswith("woodgen:"))
    assert names == sorted(schema.ATTRIBUTES)
    for name, (typ, variability) in schema.ATTRIBUTES.items():
        attr = defn.GetAttributeDefinition(name)
        assert attr.GetTypeName() == getattr(Sdf.ValueTypeNames, typ), name
        want = Sdf.VariabilityUniform if variability == "uniform" else Sdf.VariabilityVarying
        assert attr.GetVariability() == want, name
        assert attr.GetDocumentation(), f"{name} has no doc"
    kind = Usd.SchemaRegistry().GetSchemaKind(Usd.SchemaRegistry.GetTypeFromSchemaTypeName(schema.API_NAME))
    assert kind == Usd.SchemaKind.SingleApplyAPI


def test_schema_usda_declares_codeless_api():
    text = (SRC / "schema.usda").read_text()
    assert re.search(r"bool skipCodeGeneration = true", text)
    assert 'class "WoodgenAgingAPI"' in text and 'apiSchemaType = "singleApply"' in text


def test_import_woodgen_registers_before_any_stage():
    code = ("import woodgen\n"
            "from pxr import Usd\n"
            "s = Usd.Stage.CreateInMemory()\n"
            "p = s.DefinePrim('/a', 'Xform')\n"
            "p.ApplyAPI('WoodgenAgingAPI')\n"
            "assert p.HasAPI('WoodgenAgingAPI')\n"
            "print(p.GetAttribute('woodgen:crackCount').Get(), "
            "p.GetAttribute('woodgen:seed').GetTypeName())\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/",
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["0", "int64"]


def test_plugin_files_found_through_the_package():
    d = schema.plugin_dir()
    for f in ("plugInfo.json", "generatedSchema.usda", "schema.usda"):
        assert (d / f).is_file(), f
    assert schema.register() is True  # idempotent
    assert woodgen.__version__


def test_plugin_dir_falls_back_to_the_source_checkout(monkeypatch):
    """Imported from a source checkout without installing, woodgen.usd_schemas does
    not exist; the schema is then read from the repository's usd_schemas/."""
    from woodgen import schema

    if not (Path(schema.__file__).resolve().parent.parent / "usd_schemas").is_dir():
        pytest.skip("woodgen is installed, not imported from a source checkout")

    def missing(name):
        raise ModuleNotFoundError(f"No module named '{name}'")

    monkeypatch.setattr(schema.resources, "files", missing)
    d = schema.plugin_dir()
    assert d.name == "usd_schemas" and (d / "plugInfo.json").is_file() and (d / "schema.usda").is_file()
