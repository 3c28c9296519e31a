"""The colour model's numba kernels (woodgen._appearance_kernels) against the
model written out in plain numpy, on random inputs over every surface label."""

import numpy as np
import pytest

from woodgen.appearance import _colour_kernels as K
from woodgen.appearance import colour as ap
from woodgen.species import load_species


def latewood_np(P, phase, con):
    lwf = P[12]
    w = np.clip((phase - (1.0 - 1.3 * lwf)) / (0.5 * lwf), 0.0, 1.0)
    m = 0.55 * lwf
    return np.where(con < 0.0, w, m + con * (w - m))


def fractions_np(P, tau, label, up):
    tau = np.maximum(tau, 0.0)
    u = np.clip(up, -1.0, 1.0)
    top, under = np.maximum(u, 0.0), np.maximum(-u, 0.0)
    rs = np.asarray(ap.SURFACE_RATE, float)[label]
    rd = np.asarray(ap.DARKENING_RATE, float)[label]
    tg = P[13] * rs / (1.0 + ap.UP_GREYING * top) * (1.0 + ap.UNDER_GREYING * under)
    td = P[14] * rd * (1.0 + ap.UP_DARKENING * top) / (1.0 + ap.UNDER_DARKENING * under)
    return 1.0 - np.exp(-tau / (0.1 * tg)), 1.0 - np.exp(-tau / tg), 1.0 - np.exp(-tau / td)


def fresh_np(P, label, hw, phase, con):
    h = np.clip(hw, 0.0, 1.0)[:, None]
    w = latewood_np(P, phase, con)[:, None]
    side = np.where(label == 0, 0.35, 1.0)[:, None]
    base = (1.0 - h) * P[0:3] + h * P[3:6]
    band = (1.0 - w) * (P[6:9] - P[0:3]) + w * (P[9:12] - P[0:3])
    return base + side * band


def weather_np(P, lab, tau, label, phase, up, con):
    fy, fg, fd = (f[:, None] for f in fractions_np(P, tau, label, up))
    u = np.clip(up, -1.0, 1.0)
    top, under = np.maximum(u, 0.0)[:, None], np.maximum(-u, 0.0)[:, None]
    w = (latewood_np(P, phase, con) * np.where(label == 0, 0.35, 1.0))[:, None]
    e0 = np.array([1.0, 0.0, 0.0])
    grey = ap.GREY_LAB + e0 * (ap.GREY_TOP_DL * top + ap.GREY_LATEWOOD_DL * w)
    dark = (1.0 - under) * ap.DARK_LAB + under * ap.DARK_DAMP_LAB + e0 * (0.5 * ap.GREY_LATEWOOD_DL * w)
    aged = (1.0 - fd) * grey + fd * dark
    keep = np.where((label == 1)[:, None], ap.END_MEMORY * (lab - P[0:3]), 0.0)
    return (1.0 - fg) * (lab + fy * ap.YELLOWING_LAB) + fg * (aged + keep)


def rough_np(P, label, tau, phase, up, con):
    _, fg, _ = fractions_np(P, tau, label, up)
    b = np.asarray(ap.FRESH_ROUGHNESS, float)[label]
    w = latewood_np(P, phase, con)
    return np.clip(b + (ap.WEATHERED_ROUGHNESS - b) * fg - 0.08 * w * fg, 0.3, 1.0)


def lab_to_linear_np(lab):
    fy = (lab[:, 0] + 16.0) / 116.0
    f = np.stack([fy + lab[:, 1] / 500.0, fy, fy - lab[:, 2] / 200.0], 1)
    d = 6.0 / 29.0
    xyz = np.where(f > d, f ** 3, 3.0 * d * d * (f - 4.0 / 29.0)) * ap._D65
    return np.clip(xyz @ ap._M_XYZ2RGB.T, 0.0, 1.0)


@pytest.fixture(params=["hinoki", "scots_pine", "white_oak"])
def inputs(request):
    rng = np.random.default_rng(3)
    n = 400
    P = ap.species_params(load_species(request.param))
    label = rng.integers(0, 3, n)
    hw, phase = rng.random(n), rng.random(n)
    con = np.where(rng.random(n) < 0.2, -1.0, rng.random(n))
    tau, up = rng.uniform(-0.5, 12.0, n), rng.uniform(-1.2, 1.2, n)
    return P, label.astype(np.int64), hw, phase, con, tau, up


def test_fresh_weather_and_roughness_kernels_match_numpy(inputs):
    P, label, hw, phase, con, tau, up = inputs
    n = len(label)
    fresh = np.empty((n, 3))
    K.fresh_loop(P, label, hw, phase, con, fresh)
    np.testing.assert_allclose(fresh, fresh_np(P, label, hw, phase, con), rtol=0, atol=1e-12)
    lab = np.empty((n, 3))
    K.weather_loop(P, fresh, tau, label, phase, up, con, lab)
    np.testing.assert_allclose(lab, weather_np(P, fresh, tau, label, phase, up, con), rtol=0, atol=1e-10)
    rough = np.empty(n)
    K.rough_loop(P, label, tau, phase, up, con, rough)
    np.testing.assert_allclose(rough, rough_np(P, label, tau, phase, up, con), rtol=0, atol=1e-12)
    lab2, rough2 = np.empty((n, 3)), np.empty(n)
    K.surface_loop(P, label, hw, phase, tau, up, con, lab2, rough2)
    np.testing.assert_array_equal(lab2, lab)
    np.testing.assert_array_equal(rough2, rough)
    # the scalar kernels the texture baker calls
    for i in range(0, n, 37):
        fy, fg, fd = K.fractions(P, tau[i], label[i], up[i])
        np.testing.assert_allclose([fy, fg, fd], [f[i] for f in fractions_np(P, tau, label, up)], atol=1e-14)
        out = np.empty(3)
        K.weather_f(P, fresh[i], fy, fg, fd, label[i], phase[i], up[i], con[i], out)
        np.testing.assert_array_equal(out, lab[i])
        assert K.rough_f(P, label[i], fg, phase[i], con[i]) == rough[i]
        assert K.latewood(P, phase[i], con[i]) == pytest.approx(latewood_np(P, phase[i:i + 1], con[i:i + 1])[0], abs=1e-15)


def test_lab_conversions_match_numpy():
    rng = np.random.default_rng(5)
    lab = np.c_[rng.uniform(0, 100, 300), rng.uniform(-40, 40, 300), rng.uniform(-40, 60, 300)]
    want = lab_to_linear_np(lab)
    np.testing.assert_allclose(ap.lab_to_linear(lab), want, rtol=0, atol=1e-12)
    for i in range(0, 300, 17):
        lin, srgb = np.empty(3), np.empty(3)
        K.lab_to_linear(lab[i], lin)
        K.lab_to_srgb(lab[i], srgb)
        np.testing.assert_allclose(lin, want[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(srgb, ap.linear_to_srgb(want[i]), rtol=0, atol=1e-12)
