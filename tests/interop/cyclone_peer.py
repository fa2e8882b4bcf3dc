#!/usr/bin/env python3
"""Eclipse Cyclone DDS peer for tests/interop.rs, speaking the ROS 2 naming
conventions (DDS topic rt/<name>, type <pkg>::msg::dds_::<Type>_) without any
ROS installation. Publishes an airspeed sequence (including a NaN, which the
node must refuse) and a command step; records every message it receives from
the node into one JSON file (--out).

Confine it to loopback with CYCLONEDDS_URI (the test sets it).
"""
import argparse
import json
import math
import os
import time
from dataclasses import dataclass

import cyclonedds.idl.types as types
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import annotations as annotate
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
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
class Airspeed(IdlStruct, typename="freeplay_msgs::msg::dds_::Airspeed_"):
    header: Header
    true_airspeed_m_s: types.float64
    air_density_kg_m3: types.float64


@dataclass
@annotate.final
class SurfaceCommand(IdlStruct, typename="freeplay_msgs::msg::dds_::SurfaceCommand_"):
    header: Header
    deflection_rad: types.float64


@dataclass
@annotate.final
class AeroelasticState(IdlStruct, typename="freeplay_msgs::msg::dds_::AeroelasticState_"):
    header: Header
    step: types.uint64
    sim_time_s: types.float64
    true_airspeed_m_s: types.float64
    air_density_kg_m3: types.float64
    reduced_velocity: types.float64
    commanded_deflection_rad: types.float64
    pitch_rad: types.float64
    pitch_rate_rad_s: types.float64
    plunge_m: types.float64
    plunge_rate_m_s: types.float64
    induced_flow_m_s: types.float64
    gust_velocity_m_s: types.float64


@dataclass
@annotate.final
class Gust(IdlStruct, typename="freeplay_msgs::msg::dds_::Gust_"):
    header: Header
    vertical_velocity_m_s: types.float64


@dataclass
@annotate.final
class FlutterStatus(IdlStruct, typename="freeplay_msgs::msg::dds_::FlutterStatus_"):
    header: Header
    step: types.uint64
    state: types.uint8
    flag: bool
    amplitude_rad: types.float64
    frequency_hz: types.float64
    period: types.uint32
    growth_rate_per_s: types.float64
    damping_ratio: types.float64
    linear_flutter_airspeed_m_s: types.float64
    flutter_margin: types.float64
    measured_flutter_airspeed_m_s: types.float64
    measured_flutter_margin: types.float64


@dataclass
@annotate.final
class Bool(IdlStruct, typename="std_msgs::msg::dds_::Bool_"):
    data: bool


@dataclass
@annotate.final
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time


@dataclass
@annotate.final
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
@annotate.final
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: types.uint8
    name: str
    message: str
    hardware_id: str
    values: types.sequence[KeyValue]


@dataclass
@annotate.final
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: types.sequence[DiagnosticStatus]


def real(samples):
    # take() yields InvalidSample when a writer leaves; keep data only.
    return [s for s in samples if hasattr(s, "header") or hasattr(s, "data")]


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--surface", default="stabilator")
    p.add_argument("--settle", type=float, default=1.0, help="seconds to wait after the first state arrives")
    p.add_argument("--out", required=True, help="write the JSON report here")
    p.add_argument("--listen", type=float, default=0.0, help="only listen, for at most this many seconds (no inputs sent)")
    p.add_argument("--until-quiet", type=float, default=0.0,
                   help="with --listen: stop once states have arrived and none came for this many seconds")
    p.add_argument("--ready-file", default=None,
                   help="with --listen: once the node's state and /clock writers have matched (at most 20 s), "
                        "write this file, so that a test starts the run only when nothing it publishes can be "
                        "missed for want of discovery")
    args = p.parse_args()

    dp = DomainParticipant(args.domain)
    best_effort = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10000))
    latched = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal, Policy.History.KeepLast(100))
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(100))
    s = args.surface
    state_reader = DataReader(dp, Topic(dp, f"rt/{s}/state", AeroelasticState), qos=best_effort)
    status_reader = DataReader(dp, Topic(dp, f"rt/{s}/flutter_status", FlutterStatus), qos=latched)
    flag_reader = DataReader(dp, Topic(dp, f"rt/{s}/lco_flag", Bool), qos=latched)
    diag_reader = DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=reliable)
    # rclcpp's ClockQoS: best effort, keep last 1 (a deeper cache here so
    # that a slow poll keeps every tick).
    clock_reader = DataReader(dp, Topic(dp, "rt/clock", Clock), qos=best_effort)
    air_writer = DataWriter(dp, Topic(dp, "rt/air_data/airspeed", Airspeed), qos=reliable)
    command_writer = DataWriter(dp, Topic(dp, f"rt/{s}/command", SurfaceCommand), qos=reliable)

    states, statuses, flags, diagnostics, clocks = [], [], [], [], []
    sent = []

    def drain():
        for m in real(state_reader.take(N=10000)):
            states.append({"step": m.step, "sim_time_s": m.sim_time_s, "airspeed": m.true_airspeed_m_s,
                           "density": m.air_density_kg_m3, "command": m.commanded_deflection_rad,
                           "pitch": m.pitch_rad, "plunge": m.plunge_m, "frame_id": m.header.frame_id,
                           "stamp_ns": m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                           "reduced_velocity": m.reduced_velocity, "pitch_rate": m.pitch_rate_rad_s,
                           "plunge_rate": m.plunge_rate_m_s, "induced_flow": m.induced_flow_m_s})
        for m in real(status_reader.take(N=1000)):
            statuses.append({"step": m.step, "state": m.state, "flag": m.flag, "margin": m.flutter_margin,
                             "vf": m.linear_flutter_airspeed_m_s})
        for m in real(flag_reader.take(N=1000)):
            flags.append(m.data)
        for m in clock_reader.take(N=10000):
            if hasattr(m, "clock"):
                clocks.append(m.clock.sec * 10**9 + m.clock.nanosec)
        for m in real(diag_reader.take(N=100)):
            for st in m.status:
                diagnostics.append({"name": st.name, "level": st.level, "values": {kv.key: kv.value for kv in st.values}})

    def header():
        now = time.time_ns()
        return Header(Time(now // 10**9, now % 10**9), "cyclone_peer")

    held = {"airspeed": None, "command": None}

    def air(u, rho=0.0):
        sent.append(["airspeed", u if math.isfinite(u) else str(u)])
        for _ in range(3):  # a best-effort reader may miss one
            air_writer.write(Airspeed(header(), u, rho))
        if math.isfinite(u) and u >= 0:
            held["airspeed"] = u

    def wait(seconds):
        # Like flight-test tooling, keep sending the values in force (every
        # 50 ms): the node takes the latest, so repeats are harmless.
        end = time.monotonic() + seconds
        next_repeat = time.monotonic()
        while time.monotonic() < end:
            drain()
            if time.monotonic() >= next_repeat:
                next_repeat += 0.05
                if held["airspeed"] is not None:
                    air_writer.write(Airspeed(header(), held["airspeed"], 0.0))
                if held["command"] is not None:
                    command_writer.write(SurfaceCommand(header(), held["command"]))
            time.sleep(0.002)

    if args.listen:
        # Listen only (for `freeplay replay --publish`): no inputs sent.
        # With --until-quiet the end is decided by the stream, not a clock.
        if args.ready_file:
            deadline = time.monotonic() + 20
            matched = False
            while not matched and time.monotonic() < deadline:
                matched = bool(state_reader.get_matched_publications() and clock_reader.get_matched_publications())
                time.sleep(0.01)
            # The writers learn of the readers in the same exchange; a
            # moment more lets that side finish too.
            time.sleep(0.3)
            with open(args.ready_file + ".part", "w") as f:
                f.write("matched\n" if matched else "not matched in 20 s\n")
            os.replace(args.ready_file + ".part", args.ready_file)
        end = time.monotonic() + args.listen
        last_count, last_change = 0, time.monotonic()
        while time.monotonic() < end:
            wait(0.1)
            if len(states) != last_count:
                last_count, last_change = len(states), time.monotonic()
            elif args.until_quiet and states and time.monotonic() - last_change >= args.until_quiet:
                break
        with open(args.out, "w") as f:
            json.dump({"states": states, "statuses": statuses, "flags": flags, "diagnostics": diagnostics, "clocks": clocks, "sent": sent}, f)
        return

    # Discovery: wait for the node's states, then a little more for the
    # other direction to match.
    deadline = time.monotonic() + 20
    while not states and time.monotonic() < deadline:
        wait(0.1)
    wait(args.settle)
    air(40.0)
    wait(1.0)
    air(float("nan"))
    air(-5.0)
    wait(0.5)
    air(60.0)
    wait(1.0)
    sent.append(["command", 0.02])
    held["command"] = 0.02
    wait(1.0)
    air(70.0)
    wait(1.5)
    with open(args.out, "w") as f:
        json.dump({"states": states, "statuses": statuses, "flags": flags, "diagnostics": diagnostics, "clocks": clocks, "sent": sent}, f)


if __name__ == "__main__":
    main()
