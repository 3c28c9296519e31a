"""The Blender add-on (``woodgen blender-addon``): built, installed with Blender's
extension installer and driven headless through its operators in one bpy session
(tests/blender_addon_session.py), which runs this venv's woodgen.

Needs a Python with bpy (``$WOODGEN_BPY_PYTHON``; ``.ci/run`` makes one); skipped
without it. The zip's build runs everywhere. The session's tests are ``slow`` (one
Blender process making three logs and cancelling a fourth: about 45 s of CPU).
"""

import json
import os
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import woodgen
from woodgen_cli.main import main

BPY_PYTHON = os.environ.get("WOODGEN_BPY_PYTHON")
BPY_PYTHON = BPY_PYTHON and os.path.abspath(os.path.expanduser(BPY_PYTHON))
SESSION = Path(__file__).with_name("blender_addon_session.py")
WOODGEN = Path(sys.executable).with_name("woodgen")

#: The log the session makes, and what Regenerate changes (another species and
#: diameter, as a static asset).
LOG = {"species": "sugi", "diameter": 0.27, "length": 0.8, "years": 2.0, "sections": 3, "nodes": 2000,
       "seed": 3, "fps": 6, "lods": 2, "texture_size": 64,
       # the natural form's options: a butt log, chainsaw ends, the pith set off
       # the centre (the taper left to the species)
       "form": {"stem_position": "butt", "end_marks": "chainsaw", "use_pith_offset": True,
                "pith_offset": 0.15}}
#: One level of detail instead of the log's two: the LOD choice is tested on the
#: log (test_lod_choice); Regenerate changing the levels is one more value it
#: changes, and the LODs were about half of each run's CPU.
REGEN = {"species": "karamatsu", "diameter": 0.2, "age": 1.0, "lods": 1}
#: Then Regenerate back to an animated log (the static log's species and diameter).
REGEN_ANIMATED = {"seed": 7, "sections": 2, "years": 1.5}
#: Frames looked at: two inside Section 0 (its first, and one between samples),
#: one inside Section 1, the last.
FRAMES = [0, 4, 9, 18]


def test_zip_is_an_extension(tmp_path):
    out = tmp_path / "sub" / "woodgen_blender.zip"
    assert main(["blender-addon", "-o", str(out), "-q"]) == 0
    with zipfile.ZipFile(out) as z:
        names = z.namelist()
        manifest = z.read("blender_manifest.toml").decode()
        build = json.loads(z.read("woodgen_build.json"))
    assert {"blender_manifest.toml", "__init__.py", "runner.py", "importer.py"} <= set(names)
    import tomllib

    m = tomllib.loads(manifest)
    assert m["id"] == "woodgen_blender" and m["type"] == "add-on"
    assert m["version"] == woodgen.__version__ and m["blender_version_min"] == "4.2.0"
    assert build["woodgen_version"] == woodgen.__version__
    from woodgen.species import species_keys

    assert [s["key"] for s in build["species"]] == list(species_keys())
    again = tmp_path / "again.zip"
    assert main(["blender-addon", "-o", str(again), "-q"]) == 0
    assert again.read_bytes() == out.read_bytes()  # same woodgen, same bytes


def test_zip_refuses_another_extension(tmp_path, capsys):
    assert main(["blender-addon", "-o", str(tmp_path / "a.tar")]) == 2
    assert "a .zip" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_progress_json_lines(tmp_path, capsys):
    """``generate --progress json``: one JSON line a step on stderr, every stage in
    order, done never above total, the simulation's steps one by one; the summary
    still on stdout. (A small log, 1 year and 32 outline segments: the lines say
    what the stages do, whatever their size.)"""
    out = tmp_path / "p.glb"
    assert main(["generate", "--nodes", "2000", "--sections", "3", "--texture-size", "64",
                 "--years", "1", "--segments", "32",
                 "-o", str(out), "--json", "--progress", "json"]) == 0
    io = capsys.readouterr()
    lines = io.err.splitlines()
    steps = [json.loads(ln) for ln in lines]  # nothing but JSON lines
    stages = list(dict.fromkeys(s["stage"] for s in steps))
    assert stages == ["lattice", "simulate", "cracks", "mesh", "appearance", "export"]
    assert all(0 <= s["done"] <= s["total"] for s in steps)
    sim = [s["done"] for s in steps if s["stage"] == "simulate" and s["total"] == 3]
    assert sim == sorted(sim) and {1, 2, 3} <= set(sim)
    assert json.loads(io.out)["outputs"][0]["path"] == str(out)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    if not BPY_PYTHON:
        pytest.skip("no Python with bpy: set WOODGEN_BPY_PYTHON")
    work = tmp_path_factory.mktemp("addon")
    zip_path = work / "woodgen_blender.zip"
    assert main(["blender-addon", "-o", str(zip_path), "-q"]) == 0
    fake = work / "fake" / "woodgen"
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\necho 'woodgen 9.9.0'\n")
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    preset = work / "balsa.toml"
    preset.write_text('species = "balsa"\ndiameter = 0.3\n')
    job = {"work": str(work), "zip": str(zip_path), "woodgen": str(WOODGEN.parent.parent),
           "missing": str(work / "no_such_env"), "wrong_version": str(fake), "bad_preset": str(preset),
           "cancel_nodes": 10000, "log": LOG, "regen": REGEN, "frames": FRAMES,
           "regen_animated": REGEN_ANIMATED | {"fps": LOG["fps"]}}
    (work / "job.json").write_text(json.dumps(job))
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(work / "blender_user"))
    done = subprocess.run([BPY_PYTHON, str(SESSION), str(work / "job.json")], capture_output=True,
                          text=True, env=env, timeout=900)
    result = work / "result.json"
    out = json.loads(result.read_text()) if result.exists() else {}
    out["_log"] = (done.stdout + done.stderr)[-4000:]
    out["_work"] = work
    out["_root"] = work / "blender_user" / "extensions" / ".user" / "user_default" / "woodgen_blender" / "logs"
    return out


@pytest.mark.slow
def test_installs_and_registers(session):
    assert session.get("install") == ["FINISHED"], session["_log"]
    assert session["enabled"] and session["menu"]


@pytest.mark.slow
@pytest.mark.parametrize("case, words", [
    ("missing", ["woodgen not found at", "no_such_env"]),
    ("version", ["woodgen 9.9.0", f"built for woodgen {woodgen.__version__}"]),
    ("species", ["unknown species", "balsa"]),
])
def test_errors_are_reported_and_change_nothing(session, case, words):
    e = session[f"error_{case}"]
    assert e["result"] == ["CANCELLED"]
    assert all(w in e["error"] for w in words), e["error"]
    assert "\n" not in e["error"] and "Traceback" not in e["error"]
    assert e["unchanged"]


@pytest.mark.slow
def test_cancel_stops_every_process_and_leaves_no_file(session):
    c = session["cancel"]
    assert c["stages_seen"][-1] == "simulate" and c["staging_existed"], c
    # 10,000 nodes on 2+ CPUs: the drying runs in a forked worker, stopped too
    if (os.cpu_count() or 1) >= 2:
        assert c["group_processes"] >= 2
    assert c["state"] == "cancelled" and not c["alive"] and not c["staging_exists"]
    assert c["unchanged"]


@pytest.fixture(scope="module")
def usd(session):
    from pxr import Usd, UsdGeom

    log = session["log"]
    assert log["result"] == ["FINISHED"], log["error"] + session["_log"]
    folder = Path(log["props"]["woodgen_folder"])
    stage = Usd.Stage.Open(str(folder / "log.usdc"))
    return stage, UsdGeom, folder


@pytest.mark.slow
def test_log_object_and_frame_range(session, usd):
    stage, _, folder = usd
    log = session["log"]
    assert log["type"] == "MESH" and log["name"] == "Aged Log" and log["parent"] is None
    assert log["location"] == pytest.approx([1.0, 2.0, 0.5])  # at the 3D cursor
    assert [n for n in log["objects"] if n.startswith(("Aged Log", "log", "geo", "mtl"))] == ["Aged Log"]
    end = LOG["sections"] * LOG["fps"]
    assert log["range"] == [0, end] == [stage.GetStartTimeCode(), stage.GetEndTimeCode()]
    assert log["modifiers"] == [["woodgen cache", "MESH_SEQUENCE_CACHE"]]
    assert folder.parent == session["_root"] and folder.name == f"{LOG['species']}_{LOG['seed']}"
    assert not [p for p in session["_root"].iterdir() if p.name.startswith(".partial")]
    assert log["stale_removed"]  # a dead Blender's staging folder


@pytest.mark.slow
def test_custom_properties(session):
    p = session["log"]["props"]
    spec = json.loads(p["woodgen_spec"])
    assert p["woodgen_species"] == spec["species"] == LOG["species"]
    assert p["woodgen_seed"] == spec["seed"] == LOG["seed"]
    assert p["woodgen_years"] == p["woodgen_age_years"] == LOG["years"] and not p["woodgen_static"]
    for key in ("diameter", "length", "sections", "nodes", "lods", "texture_size"):
        assert spec[key] == LOG[key if key != "lods" else "lods"]
    assert spec["frames_per_section"] == LOG["fps"] and spec["up_axis"] == "Z"
    assert (spec["stem_position"], spec["end_marks"]) == ("butt", "chainsaw")
    assert spec["bark"] == "auto"  # the dialog's default: the species' choice (bark on)
    assert spec["pith_offset"] == pytest.approx(0.15) and spec["taper"] is None
    assert p["woodgen_input_hash"] == woodgen.Spec.from_mapping(spec).input_hash()
    assert p["woodgen_version"] == woodgen.__version__


@pytest.mark.slow
def test_material_wires_the_atlases(session, usd):
    _, _, folder = usd
    m = session["log"]["material"]
    assert m["slots"] == 1
    for socket, map_ in (("Base Color", "base_color"), ("Roughness", "roughness"), ("Normal", "normal")):
        assert Path(m[socket]) == folder / "log_textures" / f"atlas_{map_}.png"
        assert Path(m[socket]).is_file()


def _st(stage, UsdGeom, time):
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/log/geo/log"))
    pv = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    return np.asarray(pv.ComputeFlattened(time), np.float32)


def _colour(uv, atlas):
    h, w = atlas.shape[:2]
    x = np.clip((uv[:, 0] * w).astype(int), 0, w - 1)
    y = np.clip(((1 - uv[:, 1]) * h).astype(int), 0, h - 1)
    return atlas[y, x].mean(0)


@pytest.mark.slow
def test_right_texture_at_every_frame(session, usd):
    """At each frame Blender's UVs are the held Section's own ``st`` (its atlas
    tile), never a mix of two Sections' (USD's linear interpolation between samples)."""
    stage, UsdGeom, folder = usd
    from PIL import Image

    atlas = np.asarray(Image.open(folder / "log_textures" / "atlas_base_color.png").convert("RGB"), float)
    fps, work = LOG["fps"], session["_work"]
    colours = {}
    for frame in FRAMES:
        uv = np.load(work / f"uv_{frame}.npy")
        k = min(frame // fps, LOG["sections"])
        st = _st(stage, UsdGeom, k * fps)
        assert uv.shape == st.shape
        np.testing.assert_allclose(uv, st, atol=1e-6)
        colours[frame] = _colour(uv, atlas)
    assert np.abs(colours[0] - colours[4]).max() < 1e-9  # one Section held
    assert np.abs(colours[0] - colours[18]).max() > 1.0  # the aged Section looks different
    mid = _st(stage, UsdGeom, 4)  # what the time samples interpolate to at frame 4
    assert np.abs(mid - _st(stage, UsdGeom, 0)).max() > 1e-3  # so holding matters


@pytest.mark.slow
def test_lod_choice(session, usd):
    stage, UsdGeom, _ = usd
    lods = session["log"]["lods"]
    assert len(lods) == LOG["lods"]
    for level, (verts, path) in lods.items():
        name = "log" if level == "0" else f"log_lod{level}"
        assert path == f"/log/geo/{name}"
        pts = len(UsdGeom.Mesh(stage.GetPrimAtPath(path)).GetPointsAttr().Get(0))
        assert verts == pts
    assert lods["1"][0] < lods["0"][0] / 2


@pytest.mark.slow
def test_regenerate_in_place(session):
    r = session["regen"]
    assert r["result"] == ["FINISHED"], r["error"] + session["_log"]
    b = r["before"]
    assert r["name"] == b["name"] and r["parent"] == b["parent"] == "holder"
    np.testing.assert_allclose(r["basis"], b["basis"], atol=1e-6)
    np.testing.assert_allclose(r["world"], b["world"], atol=1e-6)
    # static now: the cache modifier went, the user's modifier stayed
    assert r["modifiers"] == [["user smooth", "SMOOTH"]]
    assert [n for n in r["objects"] if n.startswith(("Aged Log", "log", "geo", "mtl"))] == ["Aged Log"]
    assert r["cache_files"] == [] and len(r["meshes"]) == len(set(r["meshes"]))
    p = r["props"]
    spec = json.loads(p["woodgen_spec"])
    assert p["woodgen_species"] == REGEN["species"] and spec["diameter"] == REGEN["diameter"]
    assert spec["lods"] == REGEN["lods"]
    assert p["woodgen_static"] and p["woodgen_age_years"] == pytest.approx(REGEN["age"], abs=LOG["years"] / LOG["sections"])
    # what Regenerate did not change is the log's: its length, seed, Sections
    assert (spec["length"], spec["seed"], spec["sections"]) == (LOG["length"], LOG["seed"], LOG["sections"])
    assert r["material"]["slots"] == 1 and Path(r["material"]["Base Color"]).is_file()
    assert Path(r["material"]["Base Color"]).parent.parent == Path(p["woodgen_folder"])
    assert r["verts"] > 0


@pytest.mark.slow
def test_regenerate_static_to_animated(session):
    """The cache modifier comes back, first (before the user's), the frame range is
    the new animation's and the Sections show their own tiles."""
    r, first = session["regen_animated"], session["regen"]
    assert r["result"] == ["FINISHED"], r["error"] + session["_log"]
    assert r["name"] == first["name"] and r["parent"] == "holder"
    np.testing.assert_allclose(r["world"], first["before"]["world"], atol=1e-6)
    assert r["modifiers"] == [["woodgen cache", "MESH_SEQUENCE_CACHE"], ["user smooth", "SMOOTH"]]
    assert r["range"] == [0, REGEN_ANIMATED["sections"] * LOG["fps"]]
    assert len(r["cache_files"]) == 1
    p = r["props"]
    spec = json.loads(p["woodgen_spec"])
    assert not p["woodgen_static"] and p["woodgen_seed"] == REGEN_ANIMATED["seed"]
    assert (spec["species"], spec["diameter"]) == (REGEN["species"], REGEN["diameter"])
    assert (spec["sections"], spec["years"]) == (REGEN_ANIMATED["sections"], REGEN_ANIMATED["years"])
    assert r["uv_moved"] > 0.05  # the last Section's tile is not the first's


def test_addon_files_are_package_data():
    """Every file of the add-on is in pyproject's package data (so `woodgen
    blender-addon` works from an installed wheel) and in the zip."""
    import fnmatch
    import tomllib

    from woodgen.tools.blender_addon import SOURCES

    root = Path(woodgen.__file__).parent
    # the repository's pyproject (woodgen may be installed, not editable, as in CI)
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    globs = tomllib.loads(pyproject.read_text())["tool"]["setuptools"][
        "package-data"]["woodgen"]
    files = sorted(p.relative_to(root).as_posix() for p in (root / "data" / "blender_addon").iterdir()
                   if p.is_file() and p.suffix in (".py", ".toml"))
    assert files and all(any(fnmatch.fnmatch(f, g) for g in globs) for f in files)
    assert sorted(f"data/blender_addon/{n}" for n in SOURCES) == files


def _runner():
    """The add-on's runner.py (no bpy in it), loaded as a module of its own."""
    import importlib.util

    path = Path(woodgen.__file__).parent / "data" / "blender_addon" / "runner.py"
    spec = importlib.util.spec_from_file_location("woodgen_addon_runner", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_runner_finds_woodgen_every_way(tmp_path):
    """The preference may name a woodgen executable, a Python with woodgen or the
    environment's folder; each gives a command whose version is this woodgen's."""
    runner = _runner()
    env = WOODGEN.parent.parent
    python = Path(sys.executable)
    assert runner.command_for(str(WOODGEN)) == [str(WOODGEN)]
    assert runner.command_for(str(env)) == [str(env / "bin" / "woodgen")]
    assert runner.command_for(str(python)) == [str(python), "-m", "woodgen_cli"]
    bare = tmp_path / "env_without_woodgen_exe"
    (bare / "bin").mkdir(parents=True)
    fake_python = bare / "bin" / "python3"  # a Python without woodgen, as it answers
    fake_python.write_text("#!/bin/sh\necho \"$0: No module named woodgen_cli\" >&2\nexit 1\n")
    fake_python.chmod(0o755)
    assert runner.command_for(str(bare)) == [str(bare / "bin" / "python3"), "-m", "woodgen_cli"]
    for cmd in (runner.command_for(str(python)), runner.command_for(str(env))):
        assert runner.check(cmd, woodgen.__version__) == woodgen.__version__
    with pytest.raises(runner.RunnerError, match="is not a working woodgen"):
        runner.check(runner.command_for(str(bare)), woodgen.__version__)  # a Python without woodgen
    with pytest.raises(runner.RunnerError, match="not found at"):
        runner.command_for(str(tmp_path / "nothing"))
    (tmp_path / "plain.txt").write_text("")
    with pytest.raises(runner.RunnerError, match="not an executable"):
        runner.command_for(str(tmp_path / "plain.txt"))
    with pytest.raises(runner.RunnerError, match="no woodgen in"):
        runner.command_for(str(tmp_path))


@pytest.mark.parametrize("version, wanted, ok", [
    ("0.4.0", "0.4.0", True), ("0.4.7", "0.4.0", True), ("0.4.0+local", "0.4.1", True),
    ("0.5.0", "0.4.0", False), ("1.4.0", "0.4.0", False)])
def test_runner_version_fit(version, wanted, ok):
    assert _runner().fits(version, wanted) is ok


def test_runner_reads_progress_and_errors():
    runner = _runner()
    assert runner.last_error('{"stage": "lattice", "done": 0, "total": 1}\n'
                             "woodgen: error: unknown species 'balsa'\n") == "unknown species 'balsa'"
    assert runner.last_error("woodgen: interrupted (SIGTERM)\n") == "interrupted (SIGTERM)"
    shares = [runner.fraction(s, d, 4) for s, _ in runner.STAGES for d in range(5)]
    assert shares == sorted(shares) and shares[0] == 0 and shares[-1] == pytest.approx(1)
