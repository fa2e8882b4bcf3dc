#!/usr/bin/env python3
"""Regenerates the von Karman filter's fitted zeros and poles.

src/excitation/turbulence.rs shapes von Karman's vertical spectrum by the
exact factor (1 + sqrt(8/3) a p)/(1 + a p), a = 1.339, times a rational fit
of (1 + (a|p|)^2)^(-5/12): M zero-pole pairs and one closing pole, fitted
here by least squares in log magnitude over y = a|p| in [1e-2, 3e4]
(0.1-50 Hz from 20 to 260 m/s at L_w = 533.4 m). Prints the constants to
paste into VON_KARMAN_ZEROS, VON_KARMAN_POLES and VON_KARMAN_CLOSING_POLE,
and the fit's worst spectrum error in the band and beyond it.

The constants in the code came from this fit; a rerun reproduces them to
about 1e-6 relative (where the optimiser stops depends on its version).

    .venv/bin/python launch-scripts/vonkarman_fit.py [--pairs 6]
"""
import argparse

import numpy as np
from scipy.optimize import least_squares

Y_MAX = 3e4


def log_gain(params, y, pairs):
    zeros, poles, closing = np.exp(params[:pairs]), np.exp(params[pairs:2 * pairs]), np.exp(params[2 * pairs])
    s = 1j * y
    g = np.ones_like(s)
    for z, p in zip(zeros, poles):
        g *= (1 + s / z) / (1 + s / p)
    g /= 1 + s / closing
    return np.log(np.abs(g))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=6, help="zero-pole pairs (the code uses 6)")
    args = parser.parse_args()
    m = args.pairs
    y = np.logspace(-2, np.log10(Y_MAX), 600)
    target = -5 / 12 * np.log1p(y ** 2)
    # Start: poles log-uniform from 1 to Y_MAX, each zero 5/6 of a step above its pole.
    d = np.log(Y_MAX) / m
    log_poles = np.arange(m) * d
    x0 = np.concatenate([log_poles + 5 / 6 * d, log_poles, [np.log(Y_MAX) + 1]])
    fit = least_squares(lambda p: log_gain(p, y, m) - target, x0, xtol=1e-14, ftol=1e-14)
    # The spectrum is the gain squared: its relative error is exp(2 e) - 1.
    band = np.max(np.abs(log_gain(fit.x, y, m) - target))
    wide = np.logspace(-3, np.log10(3 * Y_MAX), 3000)
    beyond = np.max(np.abs(log_gain(fit.x, wide, m) + 5 / 12 * np.log1p(wide ** 2)))
    print(f"# {m} pairs: spectrum within {100 * np.expm1(2 * band):.2f} % over y in [1e-2, {Y_MAX:g}], "
          f"{100 * np.expm1(2 * beyond):.1f} % over [1e-3, {3 * Y_MAX:g}]")
    print(f"const VON_KARMAN_ZEROS: [f64; {m}] = {list(map(float, np.exp(fit.x[:m])))};")
    print(f"const VON_KARMAN_POLES: [f64; {m}] = {list(map(float, np.exp(fit.x[m:2 * m])))};")
    print(f"const VON_KARMAN_CLOSING_POLE: f64 = {float(np.exp(fit.x[2 * m]))!r};")


if __name__ == "__main__":
    main()
