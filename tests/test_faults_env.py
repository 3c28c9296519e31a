"""Faults of the environment and of input values, each in a real ``woodgen``
process: a read-only install and home (numba's cache), a low ``ulimit -v``
(libraries, textures), control characters in an output path, a non-finite
``--crack-scale``, TOML strings and bools where numbers go. Each is one line on
stderr and exit 2 before any work, never a traceback.
"""

import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import woodgen

TINY = ("--nodes", "2000", "--sections", "3", "--texture-size", "64", "-q")


def _woodgen(*args, cwd, limits=(), env=None):
    def preexec():
        for what, value in limits:
            resource.setrlimit(what, (value, value))

    return subprocess.run([sys.executable, "-m", "woodgen_cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300, preexec_fn=preexec if limits else None,
                          env=env)


def _one_line(r, *words):
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("woodgen: error: "), r.stderr
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


# numba's cache ---------------------------------------------------------------


def test_read_only_install_and_home_compile_into_a_private_temp_cache(tmp_path):
    """numba refuses a ``cache=True`` kernel when neither the package's
    ``__pycache__`` nor the user cache folder can be written. A file where each
    folder goes stands for read-only places (chmod does not stop root)."""
    pkg = tmp_path / "site"
    shutil.copytree(Path(woodgen.__file__).parent, pkg / "woodgen",
                    ignore=shutil.ignore_patterns("__pycache__"))
    for sub in ("simulation", "mesh", "appearance"):
        (pkg / "woodgen" / sub / "__pycache__").write_text("not a folder")
    home = tmp_path / "home"
    home.mkdir()
    (home / ".cache").write_text("not a folder")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env.update(HOME=str(home), TMPDIR=str(tmp), PYTHONPATH=str(pkg), PYTHONDONTWRITEBYTECODE="1")
    code = ("import os, woodgen\n"
            "from woodgen.simulation import _sawtooth_kernels as k\n"
            "print(os.environ['NUMBA_CACHE_DIR'], k.__file__)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    cache, module = r.stdout.split()
    assert Path(module).is_relative_to(pkg)
    assert Path(cache) == tmp / f"woodgen-numba-{os.getuid()}"
    assert (Path(cache).stat().st_mode & 0o777) == 0o700


def test_writable_install_leaves_numba_cache_alone():
    from woodgen._numba_cache import default_cache_writable

    assert default_cache_writable()  # this checkout
    assert "NUMBA_CACHE_DIR" not in os.environ or os.environ["NUMBA_CACHE_DIR"]


# ulimit -v ---------------------------------------------------------------


def test_low_address_space_limit_is_one_line_before_the_libraries_load(tmp_path):
    # NumPy's OpenBLAS crashes (SIGSEGV) under such a limit instead of raising
    r = _woodgen("generate", *TINY, "-o", "a.usdc", cwd=tmp_path,
                 limits=[(resource.RLIMIT_AS, 400 << 20)])
    _one_line(r, "ulimit -v", "raise it")
    assert list(tmp_path.iterdir()) == []


def test_textures_that_do_not_fit_the_address_space_ask_for_a_smaller_texture_size(tmp_path):
    r = _woodgen("generate", "--nodes", "2000", "--sections", "3", "--texture-size", "8192", "-q",
                 "-o", "a.usdc", cwd=tmp_path, limits=[(resource.RLIMIT_AS, 2500 << 20)])
    line = _one_line(r, "textures", "try a smaller --texture-size")
    assert "fewer --nodes" not in line
    assert list(tmp_path.iterdir()) == []


def test_memory_advice_names_the_larger_cost():
    from woodgen.pipeline import memory_advice

    assert memory_advice(woodgen.Spec(nodes=2000, texture_size=8192), ["a.usdc"]) == \
        "try a smaller --texture-size"
    assert memory_advice(woodgen.Spec(nodes=1_000_000, texture_size=64), ["a.usdc"]) == \
        "try fewer --nodes"


# control characters in paths ----------------------------------------------


def test_newline_in_an_output_path_stays_one_line(tmp_path, cli):
    r = cli("generate", *TINY, "-o", "no\nsuch/a\x1b[31m.usdc", cwd=tmp_path)
    line = _one_line(r, "no\\nsuch", "\\x1b[31m")
    assert "\x1b" not in line


# --crack-scale ---------------------------------------------------------------


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0", "1e9"])
def test_preview_crack_scale_must_be_finite_and_in_range(tmp_path, value, cli):
    r = cli("preview", "--nodes", "2000", "--sheet", "2", "--crack-scale", value,
                 "-o", "p.png", cwd=tmp_path)
    _one_line(r, "--crack-scale")
    assert list(tmp_path.iterdir()) == []


# TOML types ------------------------------------------------------------------


@pytest.mark.parametrize("line, key", [
    ('diameter = "0.3"', "'diameter'"),
    ('seed = "7"', "'seed'"),
    ("emc = true", "'emc'"),
    ("diameter = true", "'diameter'"),
    ('age_variants = [1, "2"]', "'age_variants'"),
    ('species_overrides = { fsp = "0.3" }', "'species_overrides.fsp'"),
    ("species_overrides = { fsp = true }", "'species_overrides.fsp'"),
])
def test_preset_string_or_bool_where_a_number_goes_is_refused(tmp_path, line, key, cli):
    (tmp_path / "p.toml").write_text(f'species = "hinoki"\nyears = 3\n{line}\n')
    r = cli("generate", "p.toml", *TINY, "-o", "a.glb", cwd=tmp_path)
    _one_line(r, key)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml"]


def test_api_raises_spec_type_error_for_strings_and_bools():
    from woodgen.errors import SpecTypeError

    for data in ({"diameter": "0.3"}, {"seed": "7"}, {"species_overrides": {"fsp": "0.3"}},
                 {"species_overrides": {"fsp": True}}, {"emc": True}, {"age_variants": [0.5, "1"]}):
        with pytest.raises(SpecTypeError):
            woodgen.Spec.from_mapping(data)
    # the CLI's comma-separated age variants stay a string that is read as numbers
    assert woodgen.Spec.from_mapping({"years": 3, "age_variants": "1,2"}).age_variants == (1.0, 2.0)


def test_farm_vary_string_is_refused_naming_the_key(tmp_path, cli):
    (tmp_path / "farm.toml").write_text('name = "{diameter}"\nformats = ["glb"]\n'
                                        '[base]\nnodes = 2000\nsections = 2\n'
                                        '[vary]\ndiameter = [0.2, "0.3"]\n')
    r = cli("batch", "farm.toml", "-o", "out", cwd=tmp_path)
    _one_line(r, "vary.diameter", "'0.3'")
    assert not (tmp_path / "out").exists()
