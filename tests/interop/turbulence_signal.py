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
from turbulence_test_points import augmented  # noqa: E402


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

    # The section and the Dryden filter (T = L / U) as one system, shared with
    # turbulence_test_points.py.
    F, G, w_row = augmented(a.airspeed_m_s, a.scale_length)
    size = F.shape[0]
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
