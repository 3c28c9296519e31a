"""The colour model's numba kernels (woodgen.appearance): scalar functions for
one point and loops over points, used for vertex colours and by the texture
baker's per-texel kernel (woodgen._texture_kernels). The numpy-facing API and
the constants are in :mod:`woodgen.appearance`; the tests compare these kernels
with the formulas written out in numpy."""

from __future__ import annotations

import numpy as np
from numba import njit

from .colour import (_D65, _M_XYZ2RGB, DARK_DAMP_LAB, DARK_LAB, DARKENING_RATE, END_MEMORY,
                         FRESH_ROUGHNESS,
                         GREY_LAB, GREY_LATEWOOD_DL, GREY_TOP_DL, SURFACE_RATE, UNDER_DARKENING,
                         UNDER_GREYING, UP_DARKENING, UP_GREYING, WEATHERED_ROUGHNESS, YELLOWING_LAB)

RATE_S = np.asarray(SURFACE_RATE, np.float64)
RATE_D = np.asarray(DARKENING_RATE, np.float64)
GREY0 = GREY_LAB.astype(np.float64)
DARK0 = DARK_LAB.astype(np.float64)
DAMP0 = DARK_DAMP_LAB.astype(np.float64)
YEL = YELLOWING_LAB.astype(np.float64)
ROUGH0 = np.asarray(FRESH_ROUGHNESS, np.float64)
M_INV = _M_XYZ2RGB.astype(np.float64)
D65 = _D65.astype(np.float64)


@njit(cache=True, inline="always")
def latewood(P, phase, con):
    lwf = P[12]
    w = min(max((phase - (1.0 - 1.3 * lwf)) / (0.5 * lwf), 0.0), 1.0)
    if con < 0.0:
        return w
    m = 0.55 * lwf
    return m + con * (w - m)


@njit(cache=True, inline="always")
def fractions(P, tau, label, up):
    tau = max(tau, 0.0)
    u = min(max(up, -1.0), 1.0)
    top, under = max(u, 0.0), max(-u, 0.0)
    tg = P[13] * RATE_S[label] / (1.0 + UP_GREYING * top) * (1.0 + UNDER_GREYING * under)
    td = P[14] * RATE_D[label] * (1.0 + UP_DARKENING * top) / (1.0 + UNDER_DARKENING * under)
    return 1.0 - np.exp(-tau / (0.1 * tg)), 1.0 - np.exp(-tau / tg), 1.0 - np.exp(-tau / td)


@njit(cache=True, inline="always")
def fresh(P, label, hw, phase, con, out):
    h = min(max(hw, 0.0), 1.0)
    w = latewood(P, phase, con)
    side = 0.35 if label == 0 else 1.0
    for k in range(3):
        base = (1.0 - h) * P[k] + h * P[3 + k]
        band = (1.0 - w) * (P[6 + k] - P[k]) + w * (P[9 + k] - P[k])
        out[k] = base + side * band


@njit(cache=True, inline="always")
def weather(P, lab, tau, label, phase, up, con, out):
    fy, fg, fd = fractions(P, tau, label, up)
    weather_f(P, lab, fy, fg, fd, label, phase, up, con, out)


@njit(cache=True, inline="always")
def weather_f(P, lab, fy, fg, fd, label, phase, up, con, out):
    """:func:`weather` with its three :func:`fractions` given (computed once a texel)."""
    u = min(max(up, -1.0), 1.0)
    top, under = max(u, 0.0), max(-u, 0.0)
    w = latewood(P, phase, con) * (0.35 if label == 0 else 1.0)
    for k in range(3):
        grey = GREY0[k]
        dark = (1.0 - under) * DARK0[k] + under * DAMP0[k]
        if k == 0:
            grey += GREY_TOP_DL * top + GREY_LATEWOOD_DL * w
            dark += 0.5 * GREY_LATEWOOD_DL * w
        aged = (1.0 - fd) * grey + fd * dark
        # weathered end grain keeps part of what set it apart from sapwood when
        # fresh (heartwood darker and browner, latewood bands)
        keep = END_MEMORY * (lab[k] - P[k]) if label == 1 else 0.0
        out[k] = (1.0 - fg) * (lab[k] + fy * YEL[k]) + fg * (aged + keep)


@njit(cache=True, inline="always")
def rough(P, label, tau, phase, up, con):
    _, fg, _ = fractions(P, tau, label, up)
    return rough_f(P, label, fg, phase, con)


@njit(cache=True, inline="always")
def rough_f(P, label, fg, phase, con):
    """:func:`rough` with the greying fraction given."""
    b = ROUGH0[label]
    w = latewood(P, phase, con)
    return min(max(b + (WEATHERED_ROUGHNESS - b) * fg - 0.08 * w * fg, 0.3), 1.0)


@njit(cache=True)
def fresh_loop(P, label, hw, phase, con, out):
    for i in range(label.shape[0]):
        fresh(P, label[i], hw[i], phase[i], con[i], out[i])


@njit(cache=True)
def weather_loop(P, lab, tau, label, phase, up, con, out):
    for i in range(label.shape[0]):
        weather(P, lab[i], tau[i], label[i], phase[i], up[i], con[i], out[i])


@njit(cache=True)
def rough_loop(P, label, tau, phase, up, con, out):
    for i in range(label.shape[0]):
        out[i] = rough(P, label[i], tau[i], phase[i], up[i], con[i])


@njit(cache=True)
def surface_loop(P, label, hw, phase, tau, up, con, lab_out, rough_out):
    tmp = np.empty(3)
    for i in range(label.shape[0]):
        fresh(P, label[i], hw[i], phase[i], con[i], tmp)
        weather(P, tmp, tau[i], label[i], phase[i], up[i], con[i], lab_out[i])
        rough_out[i] = rough(P, label[i], tau[i], phase[i], up[i], con[i])


@njit(cache=True, inline="always")
def lab_to_linear(lab, out):
    """CIELAB -> linear sRGB 0..1 (clipped), the scalar twin of appearance.lab_to_linear."""
    fy = (lab[0] + 16.0) / 116.0
    f = (fy + lab[1] / 500.0, fy, fy - lab[2] / 200.0)
    xyz = np.empty(3)
    for k in range(3):
        t = f[k]
        xyz[k] = (t * t * t if t > 6.0 / 29.0 else 3.0 * (6.0 / 29.0) ** 2 * (t - 4.0 / 29.0)) * D65[k]
    for k in range(3):
        c = M_INV[k, 0] * xyz[0] + M_INV[k, 1] * xyz[1] + M_INV[k, 2] * xyz[2]
        out[k] = min(max(c, 0.0), 1.0)


@njit(cache=True, inline="always")
def lab_to_srgb(lab, out):
    """CIELAB -> sRGB 0..1 (clipped), the scalar twin of lab_to_linear + linear_to_srgb."""
    lab_to_linear(lab, out)
    for k in range(3):
        c = out[k]
        out[k] = 12.92 * c if c <= 0.0031308 else 1.055 * c ** (1.0 / 2.4) - 0.055
