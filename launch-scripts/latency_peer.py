#!/usr/bin/env python3
"""Latency peer for launch-scripts/bench-node.sh (Eclipse Cyclone DDS, ROS 2
naming). Publishes distinct airspeeds at --rate Hz and measures, on the same
clock, the time until the first /<surface>/state carrying each one comes
back: DDS in, wait for the next step boundary, step, publish, DDS out.
Prints one JSON object with p50/p99/max in ms.

By default the peer blocks on a Cyclone WaitSet (woken by the state's
arrival), as a user's peer would; `--poll-us N` polls every N µs instead
(the peer's former way, which adds up to N µs to every sample).
"""
import argparse
import json
import os
import random
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "interop"))
from cyclone_peer import Airspeed, AeroelasticState, Header, Time, real  # noqa: E402

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402


def summary(values, prefix=""):
    """min/p50/p99/max (ms) of `values`, keys prefixed ("in_": the peer's
    write to the node's publication of the state reflecting it, "out_":
    that publication to the peer's receipt, by the source timestamp)."""
    v, n = sorted(values), len(values)
    return {f"{prefix}min_ms": v[0] if n else None, f"{prefix}p50_ms": v[n // 2] if n else None,
            f"{prefix}p99_ms": v[min(n - 1, int(n * 0.99))] if n else None, f"{prefix}max_ms": v[-1] if n else None}


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--surface", default="stabilator")
    p.add_argument("--samples", type=int, default=1000)
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--poll-us", type=float, default=0.0, help="poll every N µs instead of waiting on a WaitSet")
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
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        waitset = WaitSet(dp)
        waitset.attach(ReadCondition(reader, SampleState.Any | ViewState.Any | InstanceState.Any))
    sent = {}
    latencies, ins, outs = [], [], []
    period = 1.0 / args.rate
    # Each sample goes out at a random phase of the node's 1 ms step (a
    # 100 Hz grid alone would meet every step at the same phase, and one
    # run's figures would depend on where that phase fell).
    rng = random.Random(17)
    start = time.monotonic()
    for i in range(args.samples):
        value = 30.0 + 0.001 * (i + 1)
        message = Airspeed(Header(Time(0, 0), "latency"), value, 0.0)
        sent[value] = (time.perf_counter_ns(), time.time_ns())
        writer.write(message)
        next_send = start + (i + 1) * period + rng.uniform(0.0, 0.001)
        while True:
            left = next_send - time.monotonic()
            if left <= 0:
                break
            if waitset is not None:
                waitset.wait(duration(seconds=left))
            for m in real(reader.take(N=1000)):
                t, wall = time.perf_counter_ns(), time.time_ns()
                t0, wall0 = sent.pop(m.true_airspeed_m_s, (None, None))
                if t0 is not None:
                    latencies.append((t - t0) / 1e6)
                    # The DDS source timestamp: the node's time of publication.
                    published = m.sample_info.source_timestamp
                    ins.append((published - wall0) / 1e6)
                    outs.append((wall - published) / 1e6)
            if waitset is None:
                time.sleep(args.poll_us * 1e-6)
    print(json.dumps({"sent": args.samples, "measured": len(latencies), "peer": f"polls every {args.poll_us:g} µs" if args.poll_us else "waitset",
                      **summary(latencies), **summary(ins, "in_"), **summary(outs, "out_")}))


if __name__ == "__main__":
    main()
