"""An independent model of the typical section's response to a vertical gust,
written from the equations (docs/model.md sections 1-3 and 9, MIL-F-8785C's
Dryden and von Karman spectra), not from freeplay's code: NumPy and SciPy only.

The model is the untransformed one: thesis coordinates
x = [h, theta, h', theta', lambda_1..N] with Peters' inflow driven by the rate
of the downwash, so the gust enters as x' = A x + b1 w + b2 w'. freeplay
removes w' by a change of inflow variable; the transfer function to pitch
must not notice.

    gust_reference.py --freeplay-response R.json --csv RUN.csv --airspeed-m-s U
                      --sigma-w S --scale-length L --out OUT.json

R.json: `freeplay gust-response --json` (frequency response to pitch);
RUN.csv: `freeplay simulate --turbulence dryden:S,L --csv` sampled evenly.
OUT.json holds the figures the Rust test asserts on.
"""

import argparse
import json
import math

import numpy as np
from scipy import signal

# The thesis section (docs/model.md section 5) and the default physical scale.
A_EA, E_CG, SIGMA, R_GYR, MU, N = -1.0 / 3.0, -0.1, 0.4, 0.4, 50.0, 9
SEMI_CHORD_M, F_THETA_HZ = 0.5, 10.0
OMEGA_THETA = 2 * math.pi * F_THETA_HZ


def peters(n):
    """Peters' b, c, [A] as the thesis writes them."""
    b = np.zeros(n)
    for k in range(1, n + 1):
        sign = 1.0 if (k - 1) % 2 == 0 else -1.0
        if k < n:
            b[k - 1] = sign * math.factorial(n + k - 1) / (math.factorial(n - k - 1) * math.factorial(k) ** 2)
        else:
            b[k - 1] = sign
    c = np.array([2.0 / k for k in range(1, n + 1)])
    d = np.zeros(n)
    d[0] = 0.5
    D = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            k = i + 1
            if i == j + 1:
                D[i, j] = 1.0 / (2 * k)
            elif j == i + 1:
                D[i, j] = -1.0 / (2 * k)
    A = D + np.outer(d, b) + np.outer(c, d) + 0.5 * np.outer(c, b)
    return b, c, A


def section(v):
    """A, b1, b2 of x' = A x + b1 w + b2 w' at reduced velocity v (linear spring)."""
    a, mu = A_EA, MU
    x_theta = E_CG - A_EA
    r2 = R_GYR ** 2
    b, c, Ap = peters(N)
    Ainv = np.linalg.inv(Ap)
    M = np.array([[mu + 1, mu * x_theta - a], [mu * x_theta - a, mu * r2 + 0.125 + a * a]])
    Minv = np.linalg.inv(M)
    # Right-hand side of M [h'', theta''] in terms of [h, theta, h', theta'],
    # lambda_0 (= 1/2 b.lambda) and the gust, from the lift bracket
    # h' + V theta + (1/2 - a) theta' - lambda_0 - w (apparent mass untouched).
    K = np.array([[-mu * SIGMA ** 2, -2 * v * v], [0.0, v * v * (1 + 2 * a)]])
    K[1, 1] -= mu * r2  # the linear pitch spring
    B = np.array([[-2 * v, (2 * a - 2) * v], [(1 + 2 * a) * v, (a - 2 * a * a) * v]])
    P = np.array([2 * v, -(1 + 2 * a) * v])  # times lambda_0 (and times w: the same bracket)
    size = 4 + N
    A = np.zeros((size, size))
    b1 = np.zeros(size)
    b2 = np.zeros(size)
    A[0, 2] = A[1, 3] = 1.0
    acc_state = Minv @ np.hstack([K, B])  # 2 x 4
    acc_lambda = np.outer(Minv @ P, 0.5 * b)  # 2 x N
    acc_gust = Minv @ P
    A[2:4, 0:4] = acc_state
    A[2:4, 4:] = acc_lambda
    b1[2:4] = acc_gust
    # Inflow: [A] lambda' + V lambda = c (h'' + V theta' + (1/2 - a) theta'' - w').
    q_state = acc_state[0] + (0.5 - a) * acc_state[1]
    q_state[3] += v
    q_lambda = acc_lambda[0] + (0.5 - a) * acc_lambda[1]
    q_gust = acc_gust[0] + (0.5 - a) * acc_gust[1]
    g = Ainv @ c
    A[4:, 0:4] = np.outer(g, q_state)
    A[4:, 4:] = np.outer(g, q_lambda) - v * Ainv
    b1[4:] = g * q_gust
    b2[4:] = -g
    return A, b1, b2


def pitch_response(v, omega_nd):
    """theta per unit w (non-dimensional) at reduced frequencies omega_nd."""
    A, b1, b2 = section(v)
    out = []
    for w in np.atleast_1d(omega_nd):
        s = 1j * w
        x = np.linalg.solve(s * np.eye(A.shape[0]) - A, b1 + s * b2)
        out.append(x[1])
    return np.array(out)


def dryden(sigma, length, u, omega):
    """MIL-F-8785C vertical Dryden, one-sided per rad/s."""
    x = length * omega / u
    return sigma ** 2 * length / (math.pi * u) * (1 + 3 * x ** 2) / (1 + x ** 2) ** 2


def von_karman(sigma, length, u, omega):
    """MIL-F-8785C vertical von Karman (the exact, irrational one), one-sided per rad/s."""
    y = 1.339 * length * omega / u
    return sigma ** 2 * length / (math.pi * u) * (1 + 8.0 / 3.0 * y ** 2) / (1 + y ** 2) ** (11.0 / 6.0)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--freeplay-response", required=True)
    p.add_argument("--csv", required=True)
    p.add_argument("--airspeed-m-s", type=float, required=True)
    p.add_argument("--sigma-w", type=float, required=True)
    p.add_argument("--scale-length", type=float, required=True)
    p.add_argument("--model", choices=["dryden", "vonkarman"], default="dryden")
    p.add_argument("--out", required=True)
    a = p.parse_args()
    spectrum = dryden if a.model == "dryden" else von_karman
    scale = SEMI_CHORD_M * OMEGA_THETA
    v = a.airspeed_m_s / scale
    out = {"speed": v}

    # A steady gust: the static answer theta = -(w/U) q/(1 - q), q = (V/V_d)^2.
    v_d = math.sqrt(MU * R_GYR ** 2 / (1 + 2 * A_EA))
    q = (v / v_d) ** 2
    out["static_formula_rad_per_m_s"] = -(1.0 / a.airspeed_m_s) * q / (1 - q)
    out["static_model_rad_per_m_s"] = float(np.real(pitch_response(v, [0.0])[0])) / scale

    # freeplay's frequency response against this one.
    fr = json.load(open(a.freeplay_response))
    out["static_freeplay_rad_per_m_s"] = fr["static_pitch_rad_per_m_s"]
    f = np.array(fr["frequencies_hz"])
    theirs = (np.array(fr["pitch_re"]) + 1j * np.array(fr["pitch_im"]))
    ours = pitch_response(v, 2 * math.pi * f / OMEGA_THETA) / scale
    rel = np.abs(theirs - ours) / np.abs(ours)
    band = (f >= 2.0) & (f <= 20.0)
    out["response_max_relative_difference_2_20_hz"] = float(rel[band].max())
    out["response_points"] = int(band.sum())

    # The simulated pitch's spectrum against |H|^2 Phi_w, in 2 Hz bands.
    with open(a.csv) as fh:
        columns = fh.readline().strip().split(",")
    data = np.loadtxt(a.csv, delimiter=",", skiprows=1)
    t = data[:, columns.index("tau")] / OMEGA_THETA
    pitch = data[:, columns.index("pitch_rad")]
    gust = data[:, columns.index("gust_m_s")]
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    # Drop the first 20 s (the start from rest).
    keep = t > 20.0
    pitch, gust = pitch[keep], gust[keep]
    freq, psd_hz = signal.welch(pitch - pitch.mean(), fs=fs, nperseg=int(round(8.0 * fs)), window="hann")
    psd_rad = psd_hz / (2 * math.pi)  # one-sided, per rad/s
    omega = 2 * math.pi * freq
    predicted = np.abs(pitch_response(v, omega / OMEGA_THETA) / scale) ** 2 * spectrum(a.sigma_w, a.scale_length, a.airspeed_m_s, omega)
    bands = []
    for lo in range(2, 20, 2):
        sel = (freq >= lo) & (freq < lo + 2)
        bands.append({"from_hz": lo, "to_hz": lo + 2, "ratio": float(psd_rad[sel].sum() / predicted[sel].sum())})
    out["spectrum_bands_2_hz"] = bands
    wide = []
    for lo in (2, 8, 14):
        sel = (freq >= lo) & (freq < lo + 6)
        wide.append({"from_hz": lo, "to_hz": lo + 6, "ratio": float(psd_rad[sel].sum() / predicted[sel].sum())})
    out["spectrum_bands"] = wide
    sel = (freq >= 2) & (freq <= 20)
    out["spectrum_median_ratio_2_20_hz"] = float(np.median(psd_rad[sel] / predicted[sel]))
    out["record_s"] = float(len(pitch) * dt)
    out["gust_rms_m_s"] = float(np.sqrt(np.mean(gust ** 2)))
    # The gust's own spectrum against the standard's at 0.5-20 Hz.
    gf, gpsd = signal.welch(gust - gust.mean(), fs=fs, nperseg=int(round(8.0 * fs)), window="hann")
    gsel = (gf >= 0.5) & (gf <= 20)
    out["gust_spectrum_median_ratio"] = float(np.median(gpsd[gsel] / (2 * math.pi) / spectrum(a.sigma_w, a.scale_length, a.airspeed_m_s, 2 * math.pi * gf[gsel])))
    json.dump(out, open(a.out, "w"), indent=1)


if __name__ == "__main__":
    main()
