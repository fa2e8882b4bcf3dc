#!/usr/bin/env python3
"""A freeplay recording's measured signals as a flight-test CSV with sensor
noise, for the flutter-clearance benchmark (launch-scripts/bench-all.sh):
time_s, airspeed_m_s, pitch_rad, plunge_m and commanded_deflection_rad (the
excitation, as a flight-test team records the stick) from /<surface>/state,
with Gaussian noise of the given σ added to pitch and plunge (seeded). Reads
with the PyPI `mcap` + `mcap-ros2-support` decoder (no freeplay code).

  noisy_csv.py RECORDING SURFACE OUT.csv [--pitch-noise-rad S] [--plunge-noise-m S] [--seed N]
"""
import argparse
import csv
import random

from mcap_ros2.reader import read_ros2_messages

p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
p.add_argument("recording")
p.add_argument("surface")
p.add_argument("out")
p.add_argument("--pitch-noise-rad", type=float, default=1e-4)
p.add_argument("--plunge-noise-m", type=float, default=1e-4)
p.add_argument("--seed", type=int, default=1)
a = p.parse_args()
rng = random.Random(a.seed)
rows = []
for m in read_ros2_messages(a.recording, topics=[f"/{a.surface}/state"]):
    s = m.ros_msg
    rows.append((s.step, s.sim_time_s, s.true_airspeed_m_s, s.pitch_rad + rng.gauss(0.0, a.pitch_noise_rad), s.plunge_m + rng.gauss(0.0, a.plunge_noise_m), s.commanded_deflection_rad))
rows.sort()
with open(a.out, "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["time_s", "airspeed_m_s", "pitch_rad", "plunge_m", "commanded_deflection_rad"])
    for _, t, u, pitch, plunge, command in rows:
        w.writerow([repr(t), repr(u), repr(pitch), repr(plunge), repr(command)])
print(f"noisy_csv: {len(rows)} samples of /{a.surface}/state, noise σ {a.pitch_noise_rad} rad, {a.plunge_noise_m} m -> {a.out}")
