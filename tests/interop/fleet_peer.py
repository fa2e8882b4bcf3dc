#!/usr/bin/env python3
"""Eclipse Cyclone DDS peer for tests/two_hosts.rs: one participant that
sees several surfaces at once (however many nodes and hosts they are flown
by), then flies them all: it waits for states from every surface given,
publishes one airspeed (repeated every 50 ms, as flight-test tooling does)
and records each surface's states, so the test can check both directions.

The network it uses is whatever CYCLONEDDS_URI says (the test names the
veth interface of its own network namespace).
"""
import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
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
    p.add_argument("--surfaces", required=True, help="comma-separated surface names")
    p.add_argument("--airspeed", type=float, required=True, help="the airspeed to send once every surface is seen, m/s")
    p.add_argument("--discover", type=float, default=30.0, help="seconds to wait for every surface")
    p.add_argument("--hold", type=float, default=2.0, help="seconds to keep sending and recording")
    p.add_argument("--out", required=True)
    args = p.parse_args()

    dp = DomainParticipant(args.domain)
    best_effort = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10000))
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(100))
    surfaces = args.surfaces.split(",")
    readers = {s: DataReader(dp, Topic(dp, f"rt/{s}/state", AeroelasticState), qos=best_effort) for s in surfaces}
    air_writer = DataWriter(dp, Topic(dp, "rt/air_data/airspeed", Airspeed), qos=reliable)
    states = {s: [] for s in surfaces}

    def drain():
        for s, r in readers.items():
            for m in real(r.take(N=10000)):
                states[s].append({"step": m.step, "airspeed": m.true_airspeed_m_s, "frame_id": m.header.frame_id,
                                  "received_ns": time.time_ns()})

    deadline = time.monotonic() + args.discover
    while time.monotonic() < deadline and not all(states.values()):
        drain()
        time.sleep(0.01)
    seen_at = {s: len(v) for s, v in states.items()}
    # A moment for the other direction (our writer to their readers) to match.
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        drain()
        time.sleep(0.01)
    sent_ns = time.time_ns()
    end = time.monotonic() + args.hold
    next_send = time.monotonic()
    while time.monotonic() < end:
        if time.monotonic() >= next_send:
            next_send += 0.05
            now = time.time_ns()
            air_writer.write(Airspeed(Header(Time(now // 10**9, now % 10**9), "fleet_peer"), args.airspeed, 0.0))
        drain()
        time.sleep(0.005)
    with open(args.out, "w") as f:
        json.dump({"states": states, "seen_before_sending": seen_at, "sent_ns": sent_ns}, f)


if __name__ == "__main__":
    main()
