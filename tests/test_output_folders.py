"""`-o logs/deep/a.glb` creates the missing folders (as the README's quick start
does), and a run that fails removes the folders it created and nothing else."""

from __future__ import annotations

import pytest

import woodgen.pipeline as pipeline
from woodgen import generate
from woodgen.errors import WoodgenError
from woodgen.spec import Spec

SMALL = Spec(nodes=2000, sections=3, years=1.0, texture_size=64)


def test_missing_folders_are_created(tmp_path):
    out = tmp_path / "logs" / "deep" / "a.glb"
    s = generate(SMALL, [out], section=2)
    assert out.is_file() and out.stat().st_size == s["outputs"][0]["bytes"] > 1000
    assert s["asset"] == {"static": True, "section": 2, "age_years": pytest.approx(s["asset"]["age_years"]),
                          "sections": 3}
    assert 0 < s["asset"]["age_years"] <= 1.0


def test_failed_run_removes_the_folders_it_made(tmp_path, monkeypatch):
    (tmp_path / "logs").mkdir()
    keep = tmp_path / "logs" / "keep.txt"
    keep.write_text("mine")

    def boom(*a, **k):
        raise WoodgenError("injected failure")

    monkeypatch.setattr(pipeline, "_generate", boom)
    with pytest.raises(WoodgenError, match="injected"):
        generate(SMALL, [tmp_path / "logs" / "new" / "deeper" / "a.usda"])
    assert sorted(p.name for p in (tmp_path / "logs").iterdir()) == ["keep.txt"]
    assert keep.read_text() == "mine"


def test_folder_under_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(WoodgenError, match="is not a folder"):
        generate(SMALL, [tmp_path / "f" / "sub" / "a.usda"])
    assert [p.name for p in tmp_path.iterdir()] == ["f"]


def test_static_summary_line_gives_its_own_age(tmp_path, capsys):
    """`--age` reports the static asset's Section and age, and that Section's cracks
    (the run's last Section has more)."""
    from woodgen_cli.main import main

    args = ["generate", "--nodes", "2000", "--sections", "4", "--years", "4", "--texture-size", "64",
            "-o", str(tmp_path / "a.glb")]
    assert main(args + ["--age", "1", "--json"]) == 0
    s1 = __import__("json").loads(capsys.readouterr().out)
    assert s1["asset"]["section"] == 1 and s1["asset"]["age_years"] == pytest.approx(1.0)
    assert main(args + ["--age", "1"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "static asset at 1 years (Section 1 of 4)" in line, line
    assert f"widest {s1['cracks']['widest_opening_mm']:.2f} mm" in line
