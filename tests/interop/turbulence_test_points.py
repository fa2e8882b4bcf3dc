"""Flight-test points flown in turbulence alone (no raps), from a model
freeplay did not write: the linear-law section of gust_reference.py (the
untransformed inflow, the gust's rate in it) in MIL-F-8785C's Dryden
vertical gust, NumPy and SciPy only. What `freeplay analyze` is fed by a
team that clears a flutter envelope on turbulence response.

    turbulence_test_points.py --airspeeds-m-s 52,58,... --seconds T
        --sigma-w S [--scale-length L] --seed N [--noise-rad E]
        --out POINTS.csv --truth TRUTH.json

POINTS.csv: `time_s,airspeed_m_s,pitch_rad,plunge_m` at 200 Hz, the points
one after another (each settled for 20 s from rest first, not written).
TRUTH.json: at each point the model's two structural modes (frequency Hz,
damping ratio), and the linear flutter airspeed (bisection on the least
damped mode), all from the eigenvalues of the same model.
"""

import argparse
import json
import math

import numpy as np
from scipy import signal

from gust_reference import OMEGA_THETA, SEMI_CHORD_M, section

RATE_HZ = 200
STEP_S = 1e-3
SETTLE_S = 20.0


def augmented(airspeed_m_s, scale_length_m):
    """The section and the Dryden filter as one system driven by unit white
    noise: x' = F x + G n, with the gust w = w_row . x (before scaling to
    sigma_w). States: the section's, then the filter's z, z'."""
    scale = SEMI_CHORD_M * OMEGA_THETA
    A, b1, b2 = section(airspeed_m_s / scale)
    n = A.shape[0]
    T = scale_length_m / airspeed_m_s
    size = n + 2
    F = np.zeros((size, size))
    G = np.zeros(size)
    F[:n, :n] = OMEGA_THETA * A
    F[n, n + 1] = 1.0
    F[n + 1, n] = -1.0 / T ** 2
    F[n + 1, n + 1] = -2.0 / T
    G[n + 1] = 1.0 / T ** 2
    w_row = np.zeros(size)
    w_row[n], w_row[n + 1] = 1.0, math.sqrt(3.0) * T
    wdot_row = F[n + 1] * math.sqrt(3.0) * T
    wdot_row[n + 1] += 1.0
    wdot_in = G[n + 1] * math.sqrt(3.0) * T
    F[:n] += np.outer(OMEGA_THETA * b1 / scale, w_row) + np.outer(b2 / scale, wdot_row)
    G[:n] += b2 / scale * wdot_in
    return F, G, w_row


def fly(airspeed_m_s, seconds, sigma_w, scale_length_m, rng):
    """Pitch (rad) and plunge (m) at RATE_HZ after SETTLE_S from rest."""
    F, G, w_row = augmented(airspeed_m_s, scale_length_m)
    size = F.shape[0]
    Fd, Gd, _, _, _ = signal.cont2discrete((F, G[:, None], np.eye(size), np.zeros((size, 1))), STEP_S, method="zoh")
    Gd = Gd[:, 0]
    steps = int(round((SETTLE_S + seconds) / STEP_S))
    noise = rng.standard_normal(steps) / math.sqrt(STEP_S)
    every = int(round(1.0 / (RATE_HZ * STEP_S)))
    x = np.zeros(size)
    out = np.empty((steps // every, 3))
    j = 0
    for k in range(steps):
        if k % every == 0 and j < len(out):
            out[j] = (x[0], x[1], w_row @ x)
            j += 1
        x = Fd @ x + Gd * noise[k]
    keep = int(round(SETTLE_S * RATE_HZ))
    out = out[keep:]
    gain = sigma_w / np.sqrt(np.mean(out[:, 2] ** 2))
    plunge_m = out[:, 0] * SEMI_CHORD_M * gain
    pitch_rad = out[:, 1] * gain
    return pitch_rad, plunge_m


def modes(airspeed_m_s):
    """The two structural modes (frequency Hz, damping ratio), lowest first."""
    A, _, _ = section(airspeed_m_s / (SEMI_CHORD_M * OMEGA_THETA))
    ev = np.linalg.eigvals(A) * OMEGA_THETA
    ev = sorted((s for s in ev if s.imag > 1e-6 and -s.real / abs(s) < 0.5), key=abs)[:2]
    return [(abs(s) / (2 * math.pi), -s.real / abs(s)) for s in ev]


def flutter_airspeed_m_s():
    least = lambda u: min(z for _, z in modes(u))
    lo, hi = 40.0, 150.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if least(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--airspeeds-m-s", required=True)
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--sigma-w", type=float, required=True)
    p.add_argument("--scale-length", type=float, default=533.4)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--noise-rad", type=float, default=2e-5)
    p.add_argument("--out", required=True)
    p.add_argument("--truth", required=True)
    a = p.parse_args()
    airspeeds = [float(u) for u in a.airspeeds_m_s.split(",")]
    rng = np.random.default_rng(a.seed)
    t0 = 0.0
    with open(a.out, "w") as f:
        f.write("time_s,airspeed_m_s,pitch_rad,plunge_m\n")
        for u in airspeeds:
            pitch, plunge = fly(u, a.seconds, a.sigma_w, a.scale_length, rng)
            pitch = pitch + a.noise_rad * rng.standard_normal(len(pitch))
            plunge = plunge + a.noise_rad * SEMI_CHORD_M * rng.standard_normal(len(plunge))
            for k in range(len(pitch)):
                f.write(f"{t0 + k / RATE_HZ:.6f},{u:.3f},{pitch[k]:.9e},{plunge[k]:.9e}\n")
            t0 += len(pitch) / RATE_HZ
    truth = {
        "flutter_airspeed_m_s": flutter_airspeed_m_s(),
        "points": [{"airspeed_m_s": u, "modes": [{"frequency_hz": f, "damping_ratio": z} for f, z in modes(u)]} for u in airspeeds],
    }
    json.dump(truth, open(a.truth, "w"), indent=1)


if __name__ == "__main__":
    main()
