#!/usr/bin/env python3
"""SciPy peer for `freeplay bench`: the thesis-length run of the cubic section
in scipy.integrate.solve_ivp (RK45), written independently from docs/model.md in
the thesis' own λ coordinates (dense [A]^-1, no modal transform).

Prints one JSON object: elapsed_s, steps, nfev, amplitude_rad.
"""
import argparse
import json
import math
import time

import numpy as np
from scipy.integrate import solve_ivp


def peters(n):
    b = np.zeros(n)
    for k in range(1, n + 1):
        if k < n:
            b[k - 1] = (-1) ** (k - 1) * math.factorial(n + k - 1) / (math.factorial(n - k - 1) * math.factorial(k) ** 2)
        else:
            b[k - 1] = (-1) ** (n - 1)
    D = np.zeros((n, n))
    for i in range(1, n + 1):
        for j in range(1, n + 1):
            if i == j + 1:
                D[i - 1, j - 1] = 1 / (2 * i)
            if i == j - 1:
                D[i - 1, j - 1] = -1 / (2 * i)
    d = np.zeros(n)
    d[0] = 0.5
    c = np.array([2 / k for k in range(1, n + 1)])
    A = D + np.outer(d, b) + np.outer(c, d) + 0.5 * np.outer(c, b)
    return b, c, A


def system(V, a=-1 / 3, e=-0.1, sigma=0.4, r=0.4, mu=50.0, n=9):
    b, c, A = peters(n)
    xt = e - a
    Ms = np.array([[mu + 1, mu * xt - a], [mu * xt - a, mu * r * r + 1 / 8 + a * a]])
    K = np.array([[-mu * sigma ** 2, -2 * V * V], [0, V * V * (1 + 2 * a)]])
    B = np.array([[-2 * V, (2 * a - 2) * V], [(1 + 2 * a) * V, (a - 2 * a * a) * V]])
    P = np.array([V, -(1 + 2 * a) * V / 2])  # times sum(b * lambda)
    Mi = np.linalg.inv(Ms)
    size = n + 4
    A0 = np.zeros((size, size))
    A0[0, 2] = 1
    A0[1, 3] = 1
    A0[2:4, 0:2] = Mi @ K
    A0[2:4, 2:4] = Mi @ B
    A0[2:4, 4:] = np.outer(Mi @ P, b)
    Ai = np.linalg.inv(A)
    q = A0[2, :] + (0.5 - a) * A0[3, :]
    q[3] += V
    A0[4:, :] = np.outer(Ai @ c, q)
    A0[4:, 4:] -= V * Ai
    ell = np.zeros(size)
    ell[2:4] = Mi @ np.array([0, -mu * r * r])
    ell[4:] = Ai @ c * (ell[2] + (0.5 - a) * ell[3])
    return A0, ell


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--speed", type=float, default=1.3)
    p.add_argument("--duration", type=float, default=3e5)
    p.add_argument("--rtol", type=float, default=1e-7)
    p.add_argument("--atol", type=float, default=1e-6)
    p.add_argument("--c1", type=float, default=0.01)
    p.add_argument("--c3", type=float, default=50.0)
    args = p.parse_args()
    A0, ell = system(args.speed)
    c1, c3 = args.c1, args.c3

    def f(_t, x):
        th = x[1]
        return A0 @ x + ell * (c1 * th + c3 * th ** 3)

    x0 = np.zeros(A0.shape[0])
    x0[1] = math.radians(-3.0)
    start = time.perf_counter()
    sol = solve_ivp(f, (0.0, args.duration), x0, method="RK45", rtol=args.rtol, atol=args.atol)
    elapsed = time.perf_counter() - start
    steady = sol.t >= 0.5 * args.duration
    pitch = sol.y[1, steady]
    print(json.dumps({
        "elapsed_s": elapsed,
        "steps": int(len(sol.t) - 1),
        "nfev": int(sol.nfev),
        "amplitude_rad": float(0.5 * (pitch.max() - pitch.min())),
        "status": int(sol.status),
    }))


if __name__ == "__main__":
    main()
