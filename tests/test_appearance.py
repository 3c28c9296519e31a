"""The age-dependent colour model (woodgen.appearance), shared by USD and glTF."""

from __future__ import annotations

import numpy as np
import pytest

from conftest_usd import CRACK_OPENS, synthetic_sequence
from woodgen.appearance import colour as ap
from woodgen.appearance.params import MODEL
from woodgen.mesh.labels import CRACK, END, SIDE
from woodgen.species import load_species, species_keys


def _lab(rgb_linear):
    return ap.srgb_to_lab(ap.linear_to_srgb(rgb_linear))


def test_colour_space_round_trip():
    rng = np.random.default_rng(0)
    srgb = rng.uniform(0.02, 0.98, (200, 3))
    lab = ap.srgb_to_lab(srgb)
    back = ap.linear_to_srgb(ap.lab_to_linear(lab))
    np.testing.assert_allclose(back, srgb, atol=1e-6)
    # reference points: white is L*=100, a*=b*=0; mid-grey sRGB 0.5 is L* ~53.39
    np.testing.assert_allclose(ap.srgb_to_lab(np.array([1.0, 1.0, 1.0])), [100, 0, 0], atol=1e-3)
    assert ap.srgb_to_lab(np.array([0.5, 0.5, 0.5]))[0] == pytest.approx(53.39, abs=0.01)
    assert ap.hex_to_srgb("#FF8000").tolist() == [1.0, 128 / 255, 0.0]


def _weather(species, tau, label, phase=0.3):
    n = len(tau)
    fresh = ap.fresh_lab(species, np.full(n, 0.9), np.full(n, phase), np.zeros(n), np.full(n, label))
    return ap.weathered_lab(fresh, np.asarray(tau, float), np.full(n, label), np.full(n, phase), species)


@pytest.mark.parametrize("key", species_keys())
def test_side_greys_then_darkens_over_years(key):
    """Months: fresh wood goes silver-grey (L* 55-65, a* ~1, b* 5-8, the
    literature's weathered grey) once the greying is done but before the
    darkening has gone far; years: dirt and moulds keep darkening it, so 1, 3, 5
    and 10 years all differ by more than 2 L*; decades: dark grey-brown."""
    sp = load_species(key)
    tau = np.array([0.0, 0.02, 0.1, 0.3, 1.0, 3.0, 5.0, 10.0, 40.0])
    lab = _weather(sp, tau, SIDE)
    L, C = lab[:, 0], np.hypot(lab[:, 1], lab[:, 2])
    assert np.all(np.diff(L) < 0), L  # lightness falls monotonically
    assert C[-1] < C[0] - 5  # loses its colour
    # grey once the greying is done (4 greying times): most of the colour gone,
    # lightness in the weathered-grey range (L* 45-65 as the darkening starts)
    g = _weather(sp, np.array([4 * sp.greying_time]), SIDE)[0]
    assert np.hypot(g[1], g[2]) < 0.4 * C[0] and 45 <= g[0] <= 65, g
    years = L[[4, 5, 6, 7]]
    assert np.all(-np.diff(years) > 2.0), years
    assert 38 <= L[-1] <= 45  # decades: dark weathered grey
    assert L[0] > 65 and lab[0, 2] > 10  # fresh wood is light and yellowish


def test_orientation_top_silver_underside_dark():
    sp = load_species("hinoki")
    n = 3
    fresh = ap.fresh_lab(sp, np.full(n, 0.9), np.full(n, 0.3), np.zeros(n), np.zeros(n, int))
    up = np.array([1.0, 0.0, -1.0])
    lab5 = ap.weathered_lab(fresh, np.full(n, 5.0), np.zeros(n, int), np.full(n, 0.3), sp, up=up)
    assert lab5[0, 0] > lab5[1, 0] + 3 > lab5[2, 0] + 6  # top lighter, underside darkest
    # the top greys first
    lab_m = ap.weathered_lab(fresh, np.full(n, 0.1), np.zeros(n, int), np.full(n, 0.3), sp, up=up)
    chroma = np.hypot(lab_m[:, 1], lab_m[:, 2])
    assert chroma[0] < chroma[1] < chroma[2]


def test_relief_and_roughness_grow_with_age():
    sp = load_species("hinoki")
    tau = np.array([0.0, 1.0, 3.0, 10.0])
    from woodgen.appearance._texture_kernels import relief_depth

    d = np.array([relief_depth(ap.species_figures(sp), MODEL.relief, x) for x in tau])
    assert d[0] == 0 and np.all(np.diff(d) > 0)
    assert d[-1] == pytest.approx(sp.erosion_rate * 10 * (1 - MODEL.relief.latewood_erosion))
    r = ap.roughness(np.zeros(4, int), tau, np.full(4, 0.3), sp)
    assert np.all(np.diff(r) >= 0) and r[-1] > r[0] + 0.2


def test_greying_rate_follows_species():
    """Spruce greys within ~2 months; larch and oak keep their colour longer."""
    def grey_fraction(key, years):
        sp = load_species(key)
        fresh = _weather(sp, [0.0], SIDE)[0]
        now = _weather(sp, [years], SIDE)[0]
        return float(np.linalg.norm(now - fresh) / np.linalg.norm(np.array(MODEL.weathering.grey) - fresh))

    two_months = 2 / 12
    spruce = grey_fraction("norway_spruce", two_months)
    assert spruce > 0.6
    for slow in ("karamatsu", "white_oak"):
        assert grey_fraction(slow, two_months) < spruce - 0.15, slow
    assert grey_fraction("white_oak", two_months) < 0.4


def test_end_grain_weathers_faster_than_side_cracks_slower():
    sp = load_species("hinoki")
    tau = np.array([sp.greying_time * 0.5])
    g = np.array(MODEL.weathering.grey)
    d_side = np.linalg.norm(_weather(sp, tau, SIDE)[0] - g)
    d_end = np.linalg.norm(_weather(sp, tau, END)[0] - g)
    d_crack = np.linalg.norm(_weather(sp, tau, CRACK)[0] - g)
    assert d_end < d_side < d_crack


def test_end_grain_shows_rings():
    sp = load_species("hinoki")
    phase = np.linspace(0, 1, 50, endpoint=False)
    n = len(phase)
    for label, min_contrast in ((END, 8.0), (SIDE, 2.0)):
        lab = ap.fresh_lab(sp, np.full(n, 0.5), phase, np.zeros(n), np.full(n, label))
        assert lab[:, 0].max() - lab[:, 0].min() > min_contrast
    end = ap.fresh_lab(sp, np.full(n, 0.5), phase, np.zeros(n), np.full(n, END))
    side = ap.fresh_lab(sp, np.full(n, 0.5), phase, np.zeros(n), np.full(n, SIDE))
    # latewood (end of the ring) is darker; the side shows the bands at lower contrast
    assert end[-1, 0] < end[0, 0]
    assert np.ptp(side[:, 0]) < np.ptp(end[:, 0])


def test_vertex_colours_crack_walls_fresh_when_they_open():
    seq = synthetic_sequence(5, 2.0, topology="stable")
    sp = load_species("hinoki")
    times = seq.times
    for m in seq.meshes:
        rgb = ap.vertex_colours(m, sp, times)
        assert rgb.dtype == np.float32 and rgb.shape == (len(m.vertices), 3)
        assert np.all((rgb >= 0) & (rgb <= 1))
    crack = seq.meshes[0].vertex_label == CRACK
    side = seq.meshes[0].vertex_label == SIDE
    L_open = _lab(ap.vertex_colours(seq.meshes[CRACK_OPENS], sp, times))[:, 0]
    L_fresh = _lab(ap.vertex_colours(seq.meshes[0], sp, times))[:, 0]
    # at its opening Section the crack wall has its fresh colour; the side has greyed
    np.testing.assert_allclose(L_open[crack], L_fresh[crack], atol=0.05)
    assert L_open[crack].mean() > L_open[side].mean() + 10
    # later it greys too
    L_late = _lab(ap.vertex_colours(seq.meshes[-1], sp, times))[:, 0]
    assert L_late[crack].mean() < L_open[crack].mean() - 3


def test_mean_lightness_chroma():
    L, C = ap.mean_lightness_chroma(np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]], np.float32))
    assert L == pytest.approx(50.0, abs=1e-3) and C == pytest.approx(0.0, abs=1e-3)
