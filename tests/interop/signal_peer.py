#!/usr/bin/env python3
"""Eclipse Cyclone DDS peer for tests/interop.rs (freeplay watch): publishes
a synthetic measured signal, in real time, as a rig would, on two topics:
sensor_msgs/msg/Imu on /rig/imu (angular_velocity.y, header stamps) and
std_msgs/msg/Float64 on /rig/pitch (no stamp: the watcher uses arrival).

The signal: sensor noise, then three stick-rap responses that decay to rest
(5 Hz, damping ratio --zeta), then a sustained oscillation (the LCO) to the
end. One NaN and one repeated stamp are sent on the Imu topic; the watcher
must count them and carry on. Writes the stamps where the sustained part
began (--out JSON). Confine it to loopback with CYCLONEDDS_URI.
"""
import argparse
import json
import math
import random
import time
from dataclasses import dataclass

import cyclonedds.idl.types as types
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import annotations as annotate
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
@annotate.final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: types.int32
    nanosec: types.uint32


@dataclass
@annotate.final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
@annotate.final
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: types.float64
    y: types.float64
    z: types.float64
    w: types.float64


@dataclass
@annotate.final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: types.float64
    y: types.float64
    z: types.float64


@dataclass
@annotate.final
class Imu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
    header: Header
    orientation: Quaternion
    orientation_covariance: types.array[types.float64, 9]
    angular_velocity: Vector3
    angular_velocity_covariance: types.array[types.float64, 9]
    linear_acceleration: Vector3
    linear_acceleration_covariance: types.array[types.float64, 9]


@dataclass
@annotate.final
class Float64(IdlStruct, typename="std_msgs::msg::dds_::Float64_"):
    data: types.float64


p = argparse.ArgumentParser()
p.add_argument("--domain", type=int, required=True)
p.add_argument("--out", required=True)
p.add_argument("--rate", type=float, default=200.0)
p.add_argument("--frequency", type=float, default=5.0)
p.add_argument("--zeta", type=float, default=0.05)
p.add_argument("--amplitude", type=float, default=0.02)
p.add_argument("--noise", type=float, default=5e-5)
p.add_argument("--discovery", type=float, default=2.0)
a = p.parse_args()

qos = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(50))
dp = DomainParticipant(a.domain)
imu_w = DataWriter(dp, Topic(dp, "rt/rig/imu", Imu), qos=qos)
f64_w = DataWriter(dp, Topic(dp, "rt/rig/pitch", Float64), qos=qos)


@dataclass
@annotate.final
class ShortFloat64(IdlStruct, typename="std_msgs::msg::dds_::Float64_"):
    data: types.int8


# Wrong-layout samples under the Float64 type name (1 byte, not 8), from a
# participant of their own: the watcher counts them as undecodable.
bad_dp = DomainParticipant(a.domain)
bad_w = DataWriter(bad_dp, Topic(bad_dp, "rt/rig/pitch", ShortFloat64), qos=qos)
time.sleep(a.discovery)
for _ in range(20):
    bad_w.write(ShortFloat64(1))
    time.sleep(0.002)

rng = random.Random(3)
w = 2 * math.pi * a.frequency
wd = w * math.sqrt(1 - a.zeta ** 2)
raps = [1.0, 3.5, 6.0]
sustained_from = 10.0
end = 14.0
dt = 1.0 / a.rate
t0_wall = time.time_ns()
zero9 = [0.0] * 9
report = {"rate_hz": a.rate, "frequency_hz": a.frequency}
k = 0
while True:
    t = k * dt
    if t > end:
        break
    x = rng.gauss(0.0, a.noise)
    for r in raps:
        if t >= r:
            x += a.amplitude * math.exp(-a.zeta * w * (t - r)) * math.sin(wd * (t - r))
    if t >= sustained_from:
        x += a.amplitude * math.sin(w * (t - sustained_from))
    stamp = t0_wall + int(round(t * 1e9))
    if abs(t - sustained_from) < dt / 2:
        report["sustained_from_stamp_ns"] = stamp
        report["sustained_from_wall_ns"] = time.time_ns()
    value = float("nan") if k == 50 else x
    header = Header(Time(stamp // 1_000_000_000, stamp % 1_000_000_000), "rig")
    imu_w.write(Imu(header, Quaternion(0, 0, 0, 1), zero9, Vector3(0.0, value, 0.0), zero9, Vector3(0, 0, 0), zero9))
    if k == 60:  # the same stamp again: refused as out of order
        imu_w.write(Imu(header, Quaternion(0, 0, 0, 1), zero9, Vector3(0.0, x, 0.0), zero9, Vector3(0, 0, 0), zero9))
    f64_w.write(Float64(x))
    k += 1
    # Real time: sleep to the sample's due time.
    due = t0_wall + int(round((k * dt) * 1e9))
    delay = (due - time.time_ns()) * 1e-9
    if delay > 0:
        time.sleep(delay)
report["samples"] = k
time.sleep(0.5)
with open(a.out, "w") as f:
    json.dump(report, f)
