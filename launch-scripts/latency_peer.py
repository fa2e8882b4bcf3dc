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
    latencies = []
    period = 1.0 / args.rate
    start = time.monotonic()
    for i in range(args.samples):
        value = 30.0 + 0.001 * (i + 1)
        sent[value] = time.perf_counter_ns()
        writer.write(Airspeed(Header(Time(0, 0), "latency"), value, 0.0))
        while True:
            left = start + (i + 1) * period - time.monotonic()
            if left <= 0:
                break
            if waitset is not None:
                waitset.wait(duration(seconds=left))
            for m in real(reader.take(N=1000)):
                t = sent.pop(m.true_airspeed_m_s, None)
                if t is not None:
                    latencies.append((time.perf_counter_ns() - t) / 1e6)
            if waitset is None:
                time.sleep(args.poll_us * 1e-6)
    latencies.sort()
    n = len(latencies)
    print(json.dumps({
        "sent": args.samples, "measured": n, "peer": f"polls every {args.poll_us:g} µs" if args.poll_us else "waitset",
        "p50_ms": latencies[n // 2] if n else None,
        "p99_ms": latencies[min(n - 1, int(n * 0.99))] if n else None,
        "max_ms": latencies[-1] if n else None,
    }))


if __name__ == "__main__":
    main()
