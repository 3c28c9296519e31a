"""The ``woodgen simulate`` and ``woodgen preview`` commands:
what they print and write, read back and checked against the Python API."""

import json

import numpy as np
import pytest
from PIL import Image

import woodgen
from woodgen.tools.preview import BACKGROUND, CRACK_COLOUR
from woodgen.spec import Spec
from woodgen.simulation.states import CRACK_KINDS
from woodgen_cli.main import main

ARGS = ["--species", "hinoki", "--diameter", "0.3", "--years", "2", "--sections", "6",
        "--nodes", "2500", "--seed", "3"]


@pytest.fixture(scope="module")
def api_run():
    return woodgen.simulate(Spec(species="hinoki", diameter=0.3, years=2, sections=6, nodes=2500, seed=3))


@pytest.fixture
def reuse_api_run(api_run, monkeypatch):
    """The CLI's ``simulate`` returns the module's API run when the CLI asks for
    exactly its spec (and nothing else: no lattice or options given); any other
    spec is simulated for real. simulate() is deterministic (test_simulation),
    so the table and the previews see what their own run would give, a flag the
    CLI read wrong still shows (another spec: a real run), and the module
    simulates 2 times instead of 5. The --json test keeps a run of its own: it
    is the one that checks the CLI's run equals the API's."""
    import woodgen.simulation.run as run

    real = run.simulate

    def simulate(spec, progress=None, **kw):
        if spec != api_run.spec or kw:
            return real(spec, progress, **kw)
        n = len(api_run.states) - 1
        for k in range(1, n + 1):
            if progress is not None:
                progress(k, n)
        return api_run

    monkeypatch.setattr(run, "simulate", simulate)


@pytest.fixture(scope="module")
def json_out(api_run):
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["simulate", *ARGS, "--json"])
    assert code == 0
    return json.loads(buf.getvalue())  # one JSON object, nothing else on stdout


def test_simulate_json_is_the_api_run(json_out, api_run):
    """--json: the lattice size, and per Section time, broken springs, cracks by
    kind, widest opening, mean moisture and seconds, the same as the Python API's
    run of the same spec and seed (all but the seconds)."""
    out = json_out
    lat = api_run.lattice
    assert out["lattice"] == {"nodes": lat.n_nodes, "springs": lat.n_springs, "rings": lat.n_rings}
    assert out["spec"]["nodes"] == 2500 and out["spec"]["seed"] == 3
    rows = out["sections"]
    assert [r["section"] for r in rows] == list(range(7))
    assert [r["time_years"] for r in rows] == pytest.approx([2.0 * i / 6 for i in range(7)])
    for r, st in zip(rows, api_run.states):
        want = st.summary()
        assert {k: v for k, v in r.items() if k != "seconds"} == {k: v for k, v in want.items() if k != "seconds"}
        assert set(r["cracks"]) == set(CRACK_KINDS)
        assert r["seconds"] >= 0.0
    broken = [r["broken_springs"] for r in rows]
    assert broken == sorted(broken) and broken[-1] > 0  # never decreases; it cracked
    assert rows[-1]["widest_opening_mm"] > 0.0
    assert sum(rows[-1]["cracks"].values()) == len(api_run.states[-1].cracks)
    # the log dries from green: mean moisture falls over the first year
    mc = [r["mean_moisture_pct"] for r in rows]
    assert mc[0] > mc[3] > 0.0
    assert all(r["residual"] <= out["tolerance"] for r in rows)


def test_simulate_json_reports_the_solver_work_and_time(json_out, api_run):
    out = json_out
    assert out["solver"]["applications"] == api_run.solver_stats["applications"]
    assert out["solver"]["preconditioner_builds"] == api_run.solver_stats["preconditioner_builds"]
    t = out["timings"]
    assert t["total"] == pytest.approx(out["seconds"], abs=2e-3)
    assert sum(v for k, v in t.items() if k != "total") == pytest.approx(t["total"], abs=0.02)
    assert t["factor applications"] > 0.0 and t["local updates"] > 0.0


def test_simulate_table(capsys, api_run, reuse_api_run):
    """Without --json: a header, one row a Section with its broken springs, and
    the totals."""
    assert main(["simulate", *ARGS]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("hinoki, diameter 0.3 m, 2 years, moisture schedule")
    assert f"{api_run.lattice.n_nodes} nodes" in out[0]
    assert out[1].split()[:3] == ["sec", "years", "broken"]
    rows = out[2:9]
    assert [int(r.split()[0]) for r in rows] == list(range(7))
    assert [int(r.split()[2]) for r in rows] == [int(s.broken.sum()) for s in api_run.states]
    assert out[9].startswith("total ") and out[10].startswith("time by kind of work: ")


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--diameter", "-1"], "diameter must be in [0.02, 3] m"),
    (["simulate", "--species", "teak"], "unknown species 'teak'"),
    (["preview", "--sheet", "0", "-o", "x.png"], "--sheet must be in [1, 64]"),
    (["preview", "--size", "10", "-o", "x.png"], "--size must be in [64, 8192]"),
])
def test_bad_input_is_one_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_preview_lattice_png(tmp_path, capsys):
    path = tmp_path / "lattice.png"
    assert main(["preview", "--nodes", "2000", "--size", "300", "-o", str(path)]) == 0
    img = Image.open(path)
    assert img.format == "PNG" and img.size == (300, 300)
    a = np.asarray(img.convert("RGB")).reshape(-1, 3)
    # the section is drawn (wood colours) on the background
    assert (a != BACKGROUND).any(axis=1).mean() > 0.3
    assert "wrote" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["lattice.png"]  # no temporary left


def test_preview_contact_sheet_shows_cracks_and_moisture(tmp_path, capsys, reuse_api_run):
    """--sheet 3 --moisture: three labelled panels, Sections 0, half-way and last;
    the last panel has crack pixels, the first none (the green log), and the
    moisture tint makes the green log's panel differ from the plain one."""
    wet = tmp_path / "wet.png"
    plain = tmp_path / "plain.png"
    common = ["preview", *ARGS, "--sheet", "3", "--size", "200", "--crack-scale", "4"]
    assert main([*common, "--moisture", "-o", str(wet)]) == 0
    assert "Sections 0, 3, 6" in capsys.readouterr().out
    assert main([*common, "-o", str(plain)]) == 0
    a = np.asarray(Image.open(plain).convert("RGB"))
    label_h = a.shape[0] - 200
    assert a.shape[1] == 3 * 200 and label_h > 0
    panels = [a[label_h:, 200 * k:200 * (k + 1)] for k in range(3)]
    crack = [(p == CRACK_COLOUR).all(axis=2).sum() for p in panels]
    assert crack[0] == 0 and crack[2] > 0
    w = np.asarray(Image.open(wet).convert("RGB"))
    assert not np.array_equal(w[label_h:, :200], panels[0])
