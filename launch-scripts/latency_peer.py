#!/usr/bin/env python3
"""Latency peer for launch-scripts/bench-node.sh (Eclipse Cyclone DDS, ROS 2
naming). Publishes distinct airspeeds at --rate Hz and measures, on the same
clock, the time until the first /<surface>/state carrying each one comes
back: DDS in, wait for the next step boundary, step, publish, DDS out.
Prints one JSON object with p50/p99/max in ms, and where the time goes:
the wait for the next step boundary, the share of airspeeds that reached
the node after it, and the step's deadline to the peer's receipt.

By default the peer blocks on a Cyclone WaitSet (woken by the state's
arrival), as a user's peer would; `--poll-us N` polls every N µs instead
(the peer's former way, which adds up to N µs to every sample).

By default, too, the peer keeps its Python work off the clock, as a C or
C++ peer's would be negligible: each airspeed is serialised before its
send time and written as CDR (Cyclone's own write path), and each state is
taken as CDR and timed on arrival, its airspeed read from the CDR after.
Python's IDL codec costs some 30 µs a write and 60 µs a state here, which
`--python-codec` puts back on the clock (Cyclone's `write` and `take`).
"""
import argparse
import json
import os
import random
import struct
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "interop"))
sys.path.insert(0, os.path.dirname(__file__))
from latency_split import boundary_split, summary  # noqa: E402
from cyclone_peer import Airspeed, AeroelasticState, Header, Time, real  # noqa: E402

from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState, WaitSet  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402
from cyclonedds._clayer import ddspy_take, ddspy_write  # noqa: E402


def cdr_stamp_ns(data):
    """The header stamp (ns) of an AeroelasticState's CDR: sec (i32), nanosec (u32)."""
    sec, nsec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nsec


def cdr_airspeed(data):
    """`true_airspeed_m_s` of an AeroelasticState's CDR (little endian, as
    the node writes it): after the 4-byte encapsulation, Header (stamp: two
    4-byte words; frame_id: u32 length and bytes), `step` (u64, aligned to
    8), `sim_time_s`, then the airspeed (f64)."""
    (n,) = struct.unpack_from("<I", data, 4 + 8)
    at = 8 + 4 + n
    at += -at % 8
    return struct.unpack_from("<d", data, 4 + at + 16)[0]


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--surface", default="stabilator")
    p.add_argument("--samples", type=int, default=1000)
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--poll-us", type=float, default=0.0, help="poll every N µs instead of waiting on a WaitSet")
    p.add_argument("--python-codec", action="store_true", help="serialise and decode with Python's IDL classes on the clock (a Python user's peer)")
    p.add_argument("--step-ms", type=float, default=1.0, help="the node's step (the grid its stamps lie on)")
    p.add_argument("--dump", help="write one row per sample (JSON lines: send, state stamp, publication, receipt, all ns since the Unix epoch) to this file")
    args = p.parse_args()
    dp = DomainParticipant(args.domain)
    reader = DataReader(dp, Topic(dp, f"rt/{args.surface}/state", AeroelasticState),
                        qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10000)))
    writer = DataWriter(dp, Topic(dp, "rt/air_data/airspeed", Airspeed),
                        qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(100)))
    deadline = time.monotonic() + 20
    while not real(reader.take(N=100)) and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(1.0)
    waitset = None
    if not args.poll_us:
        waitset = WaitSet(dp)
        waitset.attach(ReadCondition(reader, SampleState.Any | ViewState.Any | InstanceState.Any))
    sent = {}
    latencies, ins, outs, rows = [], [], [], []
    period = 1.0 / args.rate
    # Each sample goes out at a random phase of the node's 1 ms step (a
    # 100 Hz grid alone would meet every step at the same phase, and one
    # run's figures would depend on where that phase fell).
    rng = random.Random(17)
    start = time.monotonic()
    mask = SampleState.Any | ViewState.Any | InstanceState.Any

    def cdr(message):
        ser = message.serialize(use_version_2=writer._use_version_2)
        return ser.ljust((len(ser) + 3) & ~3, b"\0")  # as DataWriter.write pads it

    def arrivals():
        """(perf ns, unix ns, airspeed, source timestamp) of what has arrived."""
        if args.python_codec:
            got = real(reader.take(N=1000))
            t, wall = time.perf_counter_ns(), time.time_ns()
            return [(t, wall, m.true_airspeed_m_s, m.sample_info.source_timestamp, m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec) for m in got]
        got = ddspy_take(reader._ref, mask, 1000)
        t, wall = time.perf_counter_ns(), time.time_ns()
        return [(t, wall, cdr_airspeed(data), info.source_timestamp, cdr_stamp_ns(data)) for data, info in got if info.valid_data]

    for i in range(args.samples):
        value = 30.0 + 0.001 * (i + 1)
        message = Airspeed(Header(Time(0, 0), "latency"), value, 0.0)
        payload = None if args.python_codec else cdr(message)
        sent[value] = (time.perf_counter_ns(), time.time_ns())
        if payload is None:
            writer.write(message)
        else:
            ddspy_write(writer._ref, payload)
        next_send = start + (i + 1) * period + rng.uniform(0.0, 0.001)
        while True:
            left = next_send - time.monotonic()
            if left <= 0:
                break
            if waitset is not None:
                waitset.wait(duration(seconds=left))
            for t, wall, airspeed, published, stamp in arrivals():
                t0, wall0 = sent.pop(airspeed, (None, None))
                if t0 is not None:
                    latencies.append((t - t0) / 1e6)
                    # The DDS source timestamp: the node's time of publication.
                    ins.append((published - wall0) / 1e6)
                    outs.append((wall - published) / 1e6)
                    rows.append({"airspeed_m_s": airspeed, "sent_ns": wall0, "stamp_ns": stamp, "published_ns": published, "received_ns": wall, "latency_ns": t - t0})
            if waitset is None:
                time.sleep(args.poll_us * 1e-6)
    breakdown = boundary_split(rows, args.step_ms)
    if args.dump:
        with open(args.dump, "w") as f:
            f.writelines(json.dumps(row) + "\n" for row in rows)
    print(json.dumps({"sent": args.samples, "measured": len(latencies), "peer": (f"polls every {args.poll_us:g} µs" if args.poll_us else "waitset") + (", Python codec" if args.python_codec else ""),
                      **summary(latencies), **summary(ins, "in_"), **summary(outs, "out_"), **breakdown}))


if __name__ == "__main__":
    main()
