"""A measured pitch signal in turbulence, from a model freeplay did not write:
the linear-law section of gust_reference.py (the untransformed inflow, the
gust's rate in it), driven by MIL-F-8785C's Dryden vertical gust, NumPy and
SciPy only. What `freeplay watch` would be fed from a flight in turbulence.

    turbulence_signal.py --airspeed-m-s U --sigma-w S [--scale-length L]
                         --seconds T --seed N [--lco-amplitude-rad A --lco-hz F]
                         [--noise-rad E] --out SIGNAL.csv

SIGNAL.csv: `t_s,pitch_rad` at 200 Hz. --lco-amplitude-rad adds a sustained
sinusoid (an LCO riding on the forced response). The first line after the
header is a comment-free sample; the pitch RMS of the forced response goes
to stderr.
"""

import argparse
import math
import os
import sys

import numpy as np
from scipy import signal

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gust_reference import OMEGA_THETA, SEMI_CHORD_M, section  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--airspeed-m-s", type=float, required=True)
    p.add_argument("--sigma-w", type=float, required=True)
    p.add_argument("--scale-length", type=float, default=533.4)
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--lco-amplitude-rad", type=float, default=0.0)
    p.add_argument("--lco-hz", type=float, default=4.3)
    p.add_argument("--noise-rad", type=float, default=1e-4)
    p.add_argument("--out", required=True)
    a = p.parse_args()

    scale = SEMI_CHORD_M * OMEGA_THETA
    v = a.airspeed_m_s / scale
    A, b1, b2 = section(v)
    n = A.shape[0]
    # Physical time: x' = w_th (A x + b1 w_nd) + b2 dw_nd/dt, w_nd = w / (b w_th).
    # Dryden: w = K (1 + sqrt(3) T s) / (1 + T s)^2 n, T = L / U; states z, z'.
    T = a.scale_length / a.airspeed_m_s
    size = n + 2
    F = np.zeros((size, size))
    G = np.zeros(size)
    F[:n, :n] = OMEGA_THETA * A
    F[n, n + 1] = 1.0
    F[n + 1, n] = -1.0 / T ** 2
    F[n + 1, n + 1] = -2.0 / T
    G[n + 1] = 1.0 / T ** 2
    # w (unit K) = z + sqrt(3) T z'; w' = z' + sqrt(3) T z''.
    w_row = np.zeros(size)
    w_row[n], w_row[n + 1] = 1.0, math.sqrt(3.0) * T
    wdot_row = F[n + 1] * math.sqrt(3.0) * T
    wdot_row[n + 1] += 1.0
    wdot_in = G[n + 1] * math.sqrt(3.0) * T
    F[:n] += np.outer(OMEGA_THETA * b1 / scale, w_row) + np.outer(b2 / scale, wdot_row)
    G[:n] += b2 / scale * wdot_in
    dt = 1e-3
    Fd, Gd, _, _, _ = signal.cont2discrete((F, G[:, None], np.eye(size), np.zeros((size, 1))), dt, method="zoh")
    Gd = Gd[:, 0]
    rng = np.random.default_rng(a.seed)
    steps = int(round(a.seconds / dt))
    noise = rng.standard_normal(steps) / math.sqrt(dt)
    x = np.zeros(size)
    pitch = np.empty(steps)
    w = np.empty(steps)
    for k in range(steps):
        pitch[k] = x[1]
        w[k] = w_row @ x
        x = Fd @ x + Gd * noise[k]
    # K: the gust's RMS is sigma_w (after the filter's start-up).
    settle = min(steps // 4, int(20.0 / dt))
    gain = a.sigma_w / np.sqrt(np.mean(w[settle:] ** 2))
    pitch *= gain
    print(f"pitch rms {np.sqrt(np.mean(pitch[settle:] ** 2)):.6g} rad, gust rms {a.sigma_w} m/s", file=sys.stderr)
    t = np.arange(steps) * dt
    pitch += a.lco_amplitude_rad * np.sin(2 * math.pi * a.lco_hz * t)
    every = 5  # 200 Hz
    sampled = pitch[::every] + a.noise_rad * rng.standard_normal(len(pitch[::every]))
    with open(a.out, "w") as f:
        f.write("t_s,pitch_rad\n")
        for ti, pi in zip(t[::every], sampled):
            f.write(f"{ti:.6f},{pi:.9e}\n")


if __name__ == "__main__":
    main()
