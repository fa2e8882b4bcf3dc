#!/usr/bin/env python3
"""Wrong-layout payloads under freeplay's input type names, from Eclipse
Cyclone DDS, for tests/interop.rs (issue 18): what a misconfigured or
hostile publisher sends. The DDS type name is the node's (topics match by
name), the layout is not:

- `short`: an Airspeed or a SurfaceCommand that stops after its header (the
  doubles missing): it cannot decode;
- `long`: an Airspeed with two more fields after its own, whose own fields
  are NaN: a decoder that reads the fields it knows and ignores the rest (as
  CDR decoders of final types do) gets a NaN airspeed, which the node
  refuses;
- `short_gust`, `nan_gust`, `absurd_gust`: a Gust cut after its header, a
  NaN vertical velocity and one of 45 m/s (beyond the 30 m/s limit).

Then it listens to /diagnostics and the state, and writes one JSON report
(--out): how many of each it sent, the last diagnostics, the last states.
Confine it to loopback with CYCLONEDDS_URI (the test sets it).
"""
import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cyclonedds.idl.types as types
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import annotations as annotate
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

sys.path.insert(0, str(Path(__file__).parent))
from cyclone_peer import AeroelasticState, DiagnosticArray, Gust, Header, Time, real  # noqa: E402


@dataclass
@annotate.final
class ShortAirspeed(IdlStruct, typename="freeplay_msgs::msg::dds_::Airspeed_"):
    header: Header


@dataclass
@annotate.final
class ShortCommand(IdlStruct, typename="freeplay_msgs::msg::dds_::SurfaceCommand_"):
    header: Header


@dataclass
@annotate.final
class ShortGust(IdlStruct, typename="freeplay_msgs::msg::dds_::Gust_"):
    header: Header


@dataclass
@annotate.final
class LongAirspeed(IdlStruct, typename="freeplay_msgs::msg::dds_::Airspeed_"):
    header: Header
    true_airspeed_m_s: types.float64
    air_density_kg_m3: types.float64
    extra_a: types.float64
    extra_b: str


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--surface", default="stabilator")
    p.add_argument("--count", type=int, default=200, help="payloads of each kind")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(1000))
    best_effort = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(100))
    # One participant per layout: Cyclone keeps one type per topic name in a
    # participant.
    kinds = [("short_airspeed", ShortAirspeed, "rt/air_data/airspeed"), ("short_command", ShortCommand, f"rt/{args.surface}/command"),
             ("long_airspeed", LongAirspeed, "rt/air_data/airspeed"), ("short_gust", ShortGust, "rt/air_data/gust"),
             ("nan_gust", Gust, "rt/air_data/gust"), ("absurd_gust", Gust, "rt/air_data/gust")]
    listener = DomainParticipant(args.domain)
    states = DataReader(listener, Topic(listener, f"rt/{args.surface}/state", AeroelasticState), qos=best_effort)
    diagnostics = DataReader(listener, Topic(listener, "rt/diagnostics", DiagnosticArray), qos=reliable)
    last_states, last_diag = [], None

    def drain():
        nonlocal last_diag
        for m in real(states.take(N=10000)):
            last_states.append({"step": m.step, "airspeed": m.true_airspeed_m_s, "pitch": m.pitch_rad, "gust": m.gust_velocity_m_s})
            del last_states[:-50]
        for m in real(diagnostics.take(N=100)):
            last_diag = {kv.key: kv.value for st in m.status for kv in st.values}

    deadline = time.monotonic() + 20
    while not last_states and time.monotonic() < deadline:
        drain()
        time.sleep(0.05)
    writers = []
    for name, cls, topic in kinds:
        dp = DomainParticipant(args.domain)
        writers.append((name, cls, DataWriter(dp, Topic(dp, topic, cls), qos=reliable), dp))
    # Let the node's readers match the new writers.
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        drain()
        time.sleep(0.05)
    sent = {}
    for name, cls, writer, _ in writers:
        for i in range(args.count):
            now = time.time_ns()
            header = Header(Time(now // 10**9, now % 10**9), "malformed_peer")
            if cls is LongAirspeed:
                writer.write(LongAirspeed(header, math.nan, math.nan, 1.0, "x" * (i % 40)))
            elif name == "nan_gust":
                writer.write(Gust(header, math.nan))
            elif name == "absurd_gust":
                writer.write(Gust(header, 45.0))
            else:
                writer.write(cls(header))
            if i % 20 == 0:
                drain()
                time.sleep(0.01)
        sent[name] = args.count
    # Diagnostics come once a second: wait for two more.
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        drain()
        time.sleep(0.05)
    with open(args.out, "w") as f:
        json.dump({"sent": sent, "diagnostics": last_diag, "states": last_states}, f)


if __name__ == "__main__":
    main()
