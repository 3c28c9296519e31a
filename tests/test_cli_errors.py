"""Every bad input: one clear line on stderr, exit code 2, nothing left behind."""

import os
import subprocess
import sys

import pytest

from woodgen_cli.main import main


def run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def bad_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('species = "hinoki"\ndiameter = 0.3\nyears = [1,\n')
    return p


CASES = [
    (["generate", "--species", "teak"], "unknown species 'teak'"),
    (["generate", "--diameter", "-0.3"], "diameter must be in [0.02, 3] m"),
    (["generate", "--diameter", "4"], "diameter must be in [0.02, 3] m"),
    (["generate", "--years", "-1"], "years must be in"),
    (["generate", "--nodes", "50000000"], "nodes must be in"),
    (["generate", "--nodes", "many"], "invalid int value"),
    (["generate", "--frobnicate"], "unrecognized arguments"),
    (["generate", "--schedule", "fast"], "schedule must be one of"),
    (["generate", "-o", "log.obj"], "unknown output extension '.obj'"),
    (["generate", "-o", "x.usda", "-o", "x.usda"], "given twice"),
    (["generate", "--frames-per-section", "0"], "frames_per_section must be a whole number in [1, 1000]"),
    (["generate", "--frames-per-section", "5000"], "frames_per_section must be"),
    (["generate", "--frames-per-section", "2.5"], "invalid int value"),
    (["generate", "--texture-size", "1000"], "texture_size must be a power of two from 64 to 8192"),
    (["generate", "--texture-size", "32"], "texture_size must be a power of two"),
    (["generate", "--texture-size", "16384"], "texture_size must be a power of two"),
    (["generate", "--age", "99"], "--age must be in"),
    (["generate", "--age", "1", "--section", "1"], "not both"),
    (["nosuchcommand"], "invalid choice"),
    (["batch", "/nonexistent/farm.toml", "-o", "out"], "farm spec not found"),
]


@pytest.mark.parametrize("argv, message", CASES)
def test_error_exit_2_one_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(argv, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("woodgen: error: ") and message in lines[0]
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_malformed_preset_line_number(bad_toml, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = set(tmp_path.iterdir())
    code, _, err = run(["generate", str(bad_toml)], capsys)
    assert code == 2 and "malformed TOML" in err and "line" in err
    assert set(tmp_path.iterdir()) == before


def test_unwritable_folder(tmp_path, capsys):
    if os.geteuid() == 0:
        # root ignores permission bits; a path under a regular file is unwritable for anyone
        target = tmp_path / "file.txt"
        target.write_text("x")
        out = target / "sub" / "log.usda"
        msg = "is not a folder"
    else:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o500)
        out = d / "log.usda"
        msg = "not writable"
    code, _, err = run(["generate", "-o", str(out)], capsys)
    assert code == 2 and msg in err


def test_batch_bad_farm(tmp_path, capsys):
    farm = tmp_path / "farm.toml"
    farm.write_text('count = 1\n[vary]\nspecies = ["hinoki", "teak"]\n')
    code, _, err = run(["batch", str(farm), "-o", str(tmp_path / "out")], capsys)
    assert code == 2 and "unknown species 'teak'" in err
    assert not (tmp_path / "out").exists()
    farm.write_text('count = 1\n[vary]\ndiameter = [0.2, -1]\n')
    code, _, err = run(["batch", str(farm), "-o", str(tmp_path / "out")], capsys)
    assert code == 2 and "diameter" in err


def test_real_process_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "woodgen_cli", "generate", "--diameter", "-1"],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip() == "woodgen: error: diameter must be in [0.02, 3] m, got -1"
    assert r.stdout == "" and list(tmp_path.iterdir()) == []


def test_species_listing(capsys):
    code, out, _ = run(["species"], capsys)
    assert code == 0 and "hinoki" in out and "Chamaecyparis obtusa" in out
    import json
    code, out, _ = run(["species", "--json"], capsys)
    rows = json.loads(out)
    assert {r["key"] for r in rows} >= {"hinoki", "white_oak"}
    assert all("shrinkage_tangential_pct" in r for r in rows)


def test_internal_failure_is_one_line(monkeypatch, capsys, tmp_path):
    """A numerical failure deep in the pipeline: one line, exit 1, no traceback."""
    import woodgen.pipeline as pipeline

    def boom(*a, **k):
        raise RuntimeError("Section 4: residual 0.006 above tolerance 0.005\nsecond line")

    monkeypatch.setattr(pipeline, "generate", boom)  # the CLI imports it when it runs
    monkeypatch.chdir(tmp_path)
    code, out, err = run(["generate"], capsys)
    assert code == 1
    assert err.strip().splitlines() == [
        "woodgen: error: internal error (RuntimeError: Section 4: residual 0.006 above tolerance "
        "0.005); rerun with WOODGEN_DEBUG=1 for the traceback"]
    assert list(tmp_path.iterdir()) == []
