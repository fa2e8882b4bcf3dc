#!/usr/bin/env python3
"""Writes a rosbag2-style MCAP with no freeplay code and no freeplay
metadata, as `ros2 bag record` on a rig would: airspeed and a stabilator
command as std_msgs/msg/Float64, through the PyPI `mcap-ros2-support`
writer (ros2msg schemas, cdr). For tests/analyze.rs (resim, then analyze).

  foreign_log.py OUT.mcap --points 52,61,70,79 [--hold 6] [--bad]

Test points hold each airspeed for --hold seconds with 1 degree, 50 ms
stick raps at 2 s and 4 s into each; 5 m/s^2 between points. --bad adds a
NaN airspeed and a 45 degree command, which freeplay must refuse.
"""
import argparse
import math

from mcap_ros2.writer import Writer

p = argparse.ArgumentParser()
p.add_argument("out")
p.add_argument("--points", default="52,61,70,79")
p.add_argument("--hold", type=float, default=6.0)
p.add_argument("--bad", action="store_true")
a = p.parse_args()

points = [float(v) for v in a.points.split(",")]
base = 1_790_000_000_000_000_000
events = []  # (time s, topic, value)
t = 0.0
u_prev = points[0]
raps = []
segments = []
for u in points:
    if u != u_prev:
        ramp = abs(u - u_prev) / 5.0
        segments.append((t, t + ramp, u_prev, u))
        t += ramp
    segments.append((t, t + a.hold, u, u))
    raps += [(t + 2.0, 1.0), (t + 4.0, -1.0)]
    t += a.hold
    u_prev = u
end = t
k = 0
while k * 0.02 < end:
    tk = k * 0.02
    seg = next(s for s in segments if tk < s[1])
    w = min(max((tk - seg[0]) / (seg[1] - seg[0]), 0.0), 1.0)
    events.append((tk, "/adc/tas", seg[2] + w * (seg[3] - seg[2])))
    k += 1
for at, sign in raps:
    events.append((at, "/fcs/stab_cmd", math.radians(sign)))
    events.append((at + 0.05, "/fcs/stab_cmd", 0.0))
if a.bad:
    events.append((1.01, "/adc/tas", float("nan")))
    events.append((1.51, "/fcs/stab_cmd", math.radians(45.0)))
events.sort(key=lambda e: e[0])

with open(a.out, "wb") as f:
    w = Writer(f)
    schema = w.register_msgdef("std_msgs/msg/Float64", "float64 data")
    for i, (tk, topic, value) in enumerate(events):
        ns = base + int(round(tk * 1e9))
        w.write_message(topic=topic, schema=schema, message={"data": value}, log_time=ns, publish_time=ns, sequence=i)
    w.finish()
print(f"{a.out}: {len(events)} messages over {end:.1f} s")
