#!/usr/bin/env python3
"""An rmw_zenoh-style peer for tests/zenoh.rs, on the eclipse-zenoh package
from PyPI (no ROS, no zenohd): a session in router mode stands in for
`rmw_zenohd`, and a client session of its own plays a ROS 2 node on
rmw_zenoh. It

1. finds the node and its endpoints by their liveliness tokens
   (`@ros2_lv/<domain>/**`), as `ros2 node list` / `ros2 topic list` do;
2. reads the surface's states by key expression
   (`<domain>/<surface>/state/<type>/<hash>`) and decodes their CDR with
   Cyclone DDS's Python IDL types (the same classes as cyclone_peer.py);
3. publishes Airspeed with an rmw_zenoh attachment (sequence number, source
   timestamp, gid, serialised with zenoh-ext's own serializer), and records
   the states that follow;
4. joins late on the LCO flag (transient local) with an AdvancedSubscriber
   and history, as an rmw_zenoh subscription does, and records the first
   sample it gets.

Everything it saw goes into one JSON file (--out). With --router-only it is
the router and nothing else (for `freeplay drive` over Zenoh). Loopback only: the router
listens on 127.0.0.1, multicast scouting is off.
"""
import argparse
import json
import math
import os
import sys
import time

from dataclasses import dataclass

import cyclonedds.idl.types as types
import zenoh
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import annotations as annotate
from zenoh.ext import Int64, UInt8, z_serialize

sys.path.insert(0, os.path.dirname(__file__))
from cyclone_peer import AeroelasticState, Airspeed, DiagnosticArray, Header, Time  # noqa: E402


def local_config(mode, listen=None, connect=None):
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(listen or []))
    c.insert_json5("connect/endpoints", json.dumps(connect or []))
    return c


STATE_TYPE = "freeplay_msgs::msg::dds_::AeroelasticState_"


@dataclass
@annotate.final
class Float64(IdlStruct, typename="std_msgs::msg::dds_::Float64_"):
    data: types.float64


def listen(a, peer, router, out, deadline):
    """The states of a playback (`replay --publish`), and the tokens seen while they come."""
    last = [None]

    def on_state(sample):
        s = AeroelasticState.deserialize(bytes(sample.payload.to_bytes()))
        out["states"].append({"step": s.step, "true_airspeed_m_s": s.true_airspeed_m_s})
        key = str(sample.key_expr)
        if key not in out["state_keys"]:
            out["state_keys"].append(key)
        last[0] = time.monotonic()

    sub = peer.declare_subscriber(f"{a.domain}/{a.surface}/state/{STATE_TYPE}/*", on_state)
    if a.ready_file:
        with open(a.ready_file + ".listening", "w") as f:
            f.write("ready\n")
    while time.monotonic() < deadline and (last[0] is None or time.monotonic() - last[0] < 2.0):
        if last[0] is not None and not out["tokens"]:
            out["tokens"] = [str(r.ok.key_expr) for r in peer.liveliness().get(f"@ros2_lv/{a.domain}/**", timeout=1.0) if r.ok is not None]
        time.sleep(0.05)
    sub.undeclare()
    json.dump(out, open(a.out, "w"))
    peer.close()
    if router is not None:
        router.close()
    return 0


def signal(a, peer, router, out):
    """A rig's signal at 200 Hz in real time, as tests/interop/signal_peer.py
    sends it over DDS: noise, three 5 Hz stick-rap decays (damping ratio
    0.05) at 1, 3.5 and 6 s, then from 10 s a sustained 5 Hz oscillation to 14 s."""
    import random
    rng = random.Random(3)
    pub = peer.declare_publisher(f"{a.domain}/{a.signal.strip('/')}/std_msgs::msg::dds_::Float64_/{a.float64_hash}")
    gid = tuple(UInt8(b) for b in b"freeplay-zsig\x00\x00\x01")
    w = 2 * math.pi * 5.0
    wd = w * math.sqrt(1 - 0.05 ** 2)
    start = time.monotonic()
    n = int(14.0 * 200)
    for k in range(n):
        t = k / 200.0
        x = rng.gauss(0.0, 5e-5)
        for r in (1.0, 3.5, 6.0):
            if t >= r:
                x += 0.02 * math.exp(-0.05 * w * (t - r)) * math.sin(wd * (t - r))
        if t >= 10.0:
            if "sustained_from_wall_ns" not in out:
                out["sustained_from_wall_ns"] = time.time_ns()
            x += 0.02 * math.sin(w * (t - 10.0))
        pub.put(Float64(data=x).serialize(), attachment=z_serialize((Int64(k + 1), Int64(time.time_ns()), gid)))
        left = start + (k + 1) / 200.0 - time.monotonic()
        if left > 0:
            time.sleep(left)
    out["samples"] = n
    json.dump(out, open(a.out, "w"))
    peer.close()
    if router is not None:
        router.close()
    return 0


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--endpoint", required=True, help="the router's endpoint, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--domain", type=int, required=True)
    p.add_argument("--surface", required=True)
    p.add_argument("--airspeed-topic", default="/air_data/airspeed")
    p.add_argument("--airspeed-m-s", type=float, default=31.25)
    p.add_argument("--seconds", type=float, default=20.0, help="bound on the whole run")
    p.add_argument("--ready-file", help="written once the router listens")
    p.add_argument("--out", help="the JSON report (required unless --router-only)")
    p.add_argument("--router-only", action="store_true", help="only the router, until --seconds have passed or the process is ended")
    p.add_argument("--listen-only", action="store_true", help="only read the states (a playback), until 2 s after the last")
    p.add_argument("--no-router", action="store_true", help="connect to the router at --endpoint instead of being it")
    p.add_argument("--float64-hash", help="RIHS01 hash of std_msgs/msg/Float64 (with --signal)")
    p.add_argument("--signal", metavar="TOPIC", help="publish a measured signal (std_msgs/Float64) on TOPIC for `freeplay watch`: noise, two decays, then a sustained oscillation")
    a = p.parse_args()
    zenoh.init_log_from_env_or("error")
    deadline = time.monotonic() + a.seconds
    out = {"tokens": [], "states": [], "state_keys": [], "attachments": [], "published": 0}
    # The stand-in for rmw_zenohd, unless one is already there (--no-router).
    router = None if a.no_router else zenoh.open(local_config("router", listen=[a.endpoint]))
    if a.ready_file:
        with open(a.ready_file, "w") as f:
            f.write("ready\n")
    if a.router_only:
        while time.monotonic() < deadline:
            time.sleep(0.1)
        if router is not None:
            router.close()
        return 0
    peer = zenoh.open(local_config("client", connect=[a.endpoint]))

    if a.listen_only:
        return listen(a, peer, router, out, deadline)
    if a.signal:
        return signal(a, peer, router, out)

    # 1. Liveliness: wait for the node's subscription to the airspeed topic.
    air_type = "freeplay_msgs::msg::dds_::Airspeed_"
    wanted = "%" + a.airspeed_topic.strip("/").replace("/", "%")
    sub_token = None
    while time.monotonic() < deadline and sub_token is None:
        for reply in peer.liveliness().get(f"@ros2_lv/{a.domain}/**", timeout=1.0):
            if reply.ok is None:
                continue
            key = str(reply.ok.key_expr)
            if key not in out["tokens"]:
                out["tokens"].append(key)
            parts = key.split("/")
            if len(parts) >= 12 and parts[5] == "MS" and parts[9] == wanted and parts[10] == air_type:
                sub_token = parts
        if sub_token is None:
            time.sleep(0.2)
    out["airspeed_subscription_found"] = sub_token is not None
    if sub_token is None:
        json.dump(out, open(a.out, "w"))
        return 1
    # The data key the node subscribes to, rebuilt from its token.
    air_key = f"{a.domain}/{a.airspeed_topic.strip('/')}/{air_type}/{sub_token[11]}"
    out["airspeed_key"] = air_key

    # 2. States by key expression (any hash: the test checks the one seen).
    state_type = "freeplay_msgs::msg::dds_::AeroelasticState_"

    def on_state(sample):
        key = str(sample.key_expr)
        if key not in out["state_keys"]:
            out["state_keys"].append(key)
        s = AeroelasticState.deserialize(bytes(sample.payload.to_bytes()))
        out["states"].append({"step": s.step, "sim_time_s": s.sim_time_s, "true_airspeed_m_s": s.true_airspeed_m_s, "pitch_rad": s.pitch_rad, "finite": all(math.isfinite(v) for v in (s.pitch_rad, s.plunge_m))})
        if sample.attachment is not None and len(out["attachments"]) < 50:
            out["attachments"].append(list(bytes(sample.attachment.to_bytes())))

    sub = peer.declare_subscriber(f"{a.domain}/{a.surface}/state/{state_type}/*", on_state)

    def on_diagnostics(sample):
        d = DiagnosticArray.deserialize(bytes(sample.payload.to_bytes()))
        for st in d.status:
            values = {kv.key: kv.value for kv in st.values}
            if "inputs_malformed" in values:
                out["diagnostics"] = values

    diag = peer.declare_subscriber(f"{a.domain}/diagnostics/diagnostic_msgs::msg::dds_::DiagnosticArray_/*", on_diagnostics)

    # The node's own states first (the subscription has reached the router).
    while time.monotonic() < deadline and not out["states"]:
        time.sleep(0.02)
    out["states_before_flying"] = len(out["states"])

    # 3. Fly it: airspeeds with rmw_zenoh attachments, at 50 Hz.
    pub = peer.declare_publisher(air_key)
    gid = tuple(UInt8(b) for b in b"freeplay-zpeer\x00\x01")
    seq = 0
    # What the node must refuse, count and survive: two payloads that are
    # not an Airspeed, then a NaN airspeed (well formed, invalid).
    for bad in (b"\x00\x01\x00\x00garbage", b"\x01"):
        seq += 1
        pub.put(bad, attachment=z_serialize((Int64(seq), Int64(time.time_ns()), gid)))
    seq += 1
    nan = Airspeed(header=Header(stamp=Time(sec=0, nanosec=0), frame_id="air_data"), true_airspeed_m_s=float("nan"), air_density_kg_m3=1.225)
    pub.put(nan.serialize(), attachment=z_serialize((Int64(seq), Int64(time.time_ns()), gid)))
    followed_at = None
    while time.monotonic() < deadline:
        seq += 1
        now = time.time_ns()
        msg = Airspeed(header=Header(stamp=Time(sec=now // 10**9, nanosec=now % 10**9), frame_id="air_data"), true_airspeed_m_s=a.airspeed_m_s, air_density_kg_m3=1.225)
        pub.put(msg.serialize(), attachment=z_serialize((Int64(seq), Int64(now), gid)))
        out["published"] = seq
        if followed_at is None and any(s["true_airspeed_m_s"] == a.airspeed_m_s for s in out["states"]):
            followed_at = time.monotonic()
        if followed_at is not None and time.monotonic() - followed_at > 1.0:
            break
        time.sleep(0.02)
    # The node's /diagnostics (1 Hz) after the bad inputs.
    until = time.monotonic() + 2.5
    while time.monotonic() < min(until, deadline) and int(out.get("diagnostics", {}).get("inputs_malformed", "0")) < 2:
        time.sleep(0.1)
    # 4. A late joiner, as a transient-local rmw_zenoh subscription is: an
    #    AdvancedSubscriber with history on the surface's LCO flag (latched).
    #    The node publishes the flag at its status rate (the test sets it
    #    slow), so a sample whose source timestamp is older than this
    #    subscriber can only have come from the publisher's cache.
    from zenoh.ext import HistoryConfig, declare_advanced_subscriber
    late = []

    def on_late(sample):
        if not late:
            late.append({"key": str(sample.key_expr), "received_ns": time.time_ns(), "data": bytes(sample.payload.to_bytes())[4:5].hex(),
                         "attachment": list(bytes(sample.attachment.to_bytes())) if sample.attachment is not None else None})

    out["late_declared_ns"] = time.time_ns()
    adv = declare_advanced_subscriber(peer, f"{a.domain}/{a.surface}/lco_flag/std_msgs::msg::dds_::Bool_/*", on_late,
                                      history=HistoryConfig(detect_late_publishers=True))
    until = time.monotonic() + 3.0
    while time.monotonic() < min(until, deadline) and not late:
        time.sleep(0.02)
    out["late_flag"] = late[0] if late else None
    adv.undeclare()
    sub.undeclare()
    diag.undeclare()
    out["followed"] = followed_at is not None
    json.dump(out, open(a.out, "w"))
    peer.close()
    if router is not None:
        router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
