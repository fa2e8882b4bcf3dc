#!/usr/bin/env python3
"""Latency peer over Zenoh for launch-scripts/bench-node.sh (eclipse-zenoh
from PyPI, rmw_zenoh's keys and attachments). It is also the router: a
session in router mode on --endpoint, standing in for rmw_zenohd, then a
peer session (as an rmw_zenoh node is: the router introduces it to the node
and they link directly; `--mode client` routes every sample through the
router instead) that publishes distinct airspeeds at --rate Hz, each at a
random phase of the node's step, and measures, on the same clock, the time
until the first /<surface>/state carrying each one comes back (Zenoh in,
the next step boundary, the step, Zenoh out). The states arrive in a
callback on Zenoh's thread, which timestamps them at once (before
decoding; each airspeed is serialised before its clock starts); their
attachment's source timestamp (the node's time of publication) splits the
total into in and out, and each state's stamp (its step's deadline) splits
it at the step boundary (latency_split.py). Prints one JSON object with
min/p50/p99/max in ms.

Start it first (it writes --ready-file when the router listens), then the
node with RMW_IMPLEMENTATION=rmw_zenoh_cpp and its router endpoint.
"""
import argparse
import json
import os
import random
import sys
import threading
import time

import zenoh
from zenoh.ext import Int64, UInt8, z_serialize

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "interop"))
from cyclone_peer import AeroelasticState, Airspeed, Header, Time  # noqa: E402
from zenoh_peer import local_config  # noqa: E402
sys.path.insert(0, os.path.dirname(__file__))
from latency_split import boundary_split, summary  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--surface", default="stabilator")
    p.add_argument("--samples", type=int, default=1000)
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--ready-file")
    p.add_argument("--step-ms", type=float, default=1.0, help="the node's step (the grid its stamps lie on)")
    p.add_argument("--mode", choices=("peer", "client"), default="peer",
                   help="peer (as an rmw_zenoh node: a direct link to the node once the router has introduced them) or client (every sample through the router)")
    a = p.parse_args()
    zenoh.init_log_from_env_or("error")
    router = zenoh.open(local_config("router", listen=[a.endpoint]))
    if a.ready_file:
        open(a.ready_file, "w").write("ready\n")
    peer = zenoh.open(local_config(a.mode, connect=[a.endpoint], listen=["tcp/127.0.0.1:0"] if a.mode == "peer" else []))
    lock = threading.Lock()
    arrived = []  # (perf_counter_ns, unix ns, airspeed, publication unix ns) of every state

    def on_state(sample):
        t, wall = time.perf_counter_ns(), time.time_ns()
        s = AeroelasticState.deserialize(bytes(sample.payload.to_bytes()))
        # rmw_zenoh's attachment: sequence number, then the source
        # timestamp (the node's time of publication), little-endian i64s.
        att = bytes(sample.attachment.to_bytes()) if sample.attachment is not None else b""
        published = int.from_bytes(att[8:16], "little", signed=True) if len(att) >= 16 else wall
        with lock:
            arrived.append((t, wall, s.true_airspeed_m_s, published, s.header.stamp.sec * 1_000_000_000 + s.header.stamp.nanosec))

    sub = peer.declare_subscriber(f"{a.domain}/{a.surface}/state/freeplay_msgs::msg::dds_::AeroelasticState_/*", on_state)
    # The node's airspeed key, from its subscription's liveliness token.
    air_key = None
    deadline = time.monotonic() + 30
    while air_key is None and time.monotonic() < deadline:
        for reply in peer.liveliness().get(f"@ros2_lv/{a.domain}/**", timeout=1.0):
            parts = str(reply.ok.key_expr).split("/") if reply.ok is not None else []
            if len(parts) >= 12 and parts[5] == "MS" and parts[10] == "freeplay_msgs::msg::dds_::Airspeed_":
                air_key = f"{a.domain}/{parts[9].replace('%', '/').strip('/')}/{parts[10]}/{parts[11]}"
        time.sleep(0.1)
    while not arrived and time.monotonic() < deadline:
        time.sleep(0.01)
    if air_key is None or not arrived:
        print(json.dumps({"sent": 0, "measured": 0, "error": "no node found on Zenoh"}))
        return 1
    time.sleep(1.0)
    pub = peer.declare_publisher(air_key)
    gid = tuple(UInt8(b) for b in b"freeplay-zlat\x00\x00\x01")
    sent = {}
    period = 1.0 / a.rate
    # Each sample goes out at a random phase of the node's 1 ms step (a
    # 100 Hz grid alone would meet every step at the same phase).
    rng = random.Random(17)
    start = time.monotonic()
    for i in range(a.samples):
        left = start + i * period + rng.uniform(0.0, 0.001) - time.monotonic()
        if left > 0:
            time.sleep(left)
        value = 30.0 + 0.001 * (i + 1)
        # Serialised before the clock starts (Python's IDL codec costs some
        # 30 µs a message; a C or C++ peer's next to nothing).
        payload = Airspeed(Header(Time(0, 0), "latency"), value, 0.0).serialize()
        sent[value] = (time.perf_counter_ns(), time.time_ns())
        pub.put(payload, attachment=z_serialize((Int64(i + 1), Int64(time.time_ns()), gid)))
    time.sleep(0.5)
    sub.undeclare()
    latencies, ins, outs, rows = [], [], [], []
    with lock:
        for t, wall, u, published, stamp in arrived:
            t0, wall0 = sent.pop(u, (None, None))
            if t0 is not None and t > t0:
                latencies.append((t - t0) / 1e6)
                ins.append((published - wall0) / 1e6)
                outs.append((wall - published) / 1e6)
                rows.append({"sent_ns": wall0, "stamp_ns": stamp, "received_ns": wall})
    n = len(latencies)
    print(json.dumps({"sent": a.samples, "measured": n, "peer": "zenoh callback", **summary(latencies), **summary(ins, "in_"), **summary(outs, "out_"), **boundary_split(rows, a.step_ms)}))
    peer.close()
    router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
