"""An independent Foxglove WebSocket client for freeplay's view, written from
the protocol's specification (github.com/foxglove/ws-protocol, docs/spec.md),
not from the server's code: Python `websockets` from PyPI, and the
`mcap-ros2-support` decoder for the CDR the server sends, built from the
ros2msg schemas it advertises.

    view_client.py session URL --out REPORT.json [--airspeed-topic T]
        connects with foxglove.sdk.v1; records serverInfo and the channels;
        subscribes and decodes states, statuses, flags and diagnostics;
        publishes an airspeed (CDR), then a NaN, then one in JSON; gets and
        sets parameters (one refused); calls the reset service.
    view_client.py replay URL --out REPORT.json
        a served recording: states while playing, none while paused, and the
        run's time against the wall's at speed 4.
    view_client.py read URL --out REPORT.json --seconds S
        subscribes to everything and reads as fast as it can (the benchmark).
    view_client.py slow URL --out REPORT.json --seconds S --read-hz R
        subscribes to everything with a small receive buffer and reads R
        messages a second: a slow client.

It asserts nothing; the Rust test reads the report.
"""

import argparse
import asyncio
import json
import math
import socket
import struct
import time

import websockets
from mcap_ros2._dynamic import generate_dynamic

SUBPROTOCOL = "foxglove.sdk.v1"


def cdr_header(sec, nanosec, frame_id=""):
    """CDR little-endian encapsulation + std_msgs/Header (stamp, frame_id)."""
    raw = frame_id.encode() + b"\0"
    out = b"\x00\x01\x00\x00" + struct.pack("<iiI", sec, nanosec, len(raw)) + raw
    return out


def pad_to(buf, align):
    body = len(buf) - 4  # alignment counts from after the encapsulation
    return buf + b"\0" * ((-body) % align)


def airspeed_cdr(v, rho=0.0):
    now = time.time()
    buf = pad_to(cdr_header(int(now), int((now % 1) * 1e9)), 8)
    return buf + struct.pack("<dd", v, rho)


class Client:
    def __init__(self, ws):
        self.ws = ws
        self.info = None
        self.channels = {}
        self.services = {}
        self.decoders = {}
        self.subs = {}
        self.received = {}  # topic -> list of decoded dicts
        self.texts = []
        self.binary_ops = {}
        self.service_responses = []

    async def hello(self):
        while self.info is None or not self.channels or (self.live() and not self.services):
            msg = json.loads(await asyncio.wait_for(self.ws.recv(), 10))
            self.on_text(msg)

    def live(self):
        return self.info is not None and "services" in self.info.get("capabilities", [])

    def on_text(self, msg):
        op = msg.get("op")
        if op == "serverInfo":
            self.info = msg
        elif op == "advertise":
            for c in msg["channels"]:
                self.channels[c["id"]] = c
        elif op == "advertiseServices":
            for s in msg["services"]:
                self.services[s["name"]] = s
        else:
            self.texts.append(msg)

    def decoder(self, channel):
        name = channel["schemaName"]
        if name not in self.decoders:
            self.decoders[name] = generate_dynamic(name, channel["schema"])[name]
        return self.decoders[name]

    async def subscribe(self, topics):
        subs = []
        for cid, c in self.channels.items():
            if c["topic"] in topics:
                sid = len(self.subs) + 1
                self.subs[sid] = c
                subs.append({"id": sid, "channelId": cid})
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def on_binary(self, data):
        op = data[0]
        self.binary_ops[op] = self.binary_ops.get(op, 0) + 1
        if op == 1:
            sid, t = struct.unpack_from("<IQ", data, 1)
            c = self.subs.get(sid)
            if c is None:
                return
            m = self.decoder(c)(data[13:])
            self.received.setdefault(c["topic"], []).append((t, m))
        elif op == 3:
            service, call, n = struct.unpack_from("<III", data, 1)
            encoding = data[13:13 + n].decode()
            self.service_responses.append((service, call, encoding, data[13 + n:]))

    async def pump(self, seconds, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                m = await asyncio.wait_for(self.ws.recv(), max(0.01, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if isinstance(m, bytes):
                self.on_binary(m)
            else:
                self.on_text(json.loads(m))
            if until is not None and until():
                return True
        return until() if until else True

    def texts_with(self, op, **kw):
        return [t for t in self.texts if t.get("op") == op and all(t.get(k) == v for k, v in kw.items())]


def state_airspeeds(c, surface):
    return [m.true_airspeed_m_s for _, m in c.received.get(f"/{surface}/state", [])]


def diag_value(m, key):
    for s in m.status:
        for kv in s.values:
            if kv.key == key:
                return kv.value
    return None


async def session(url, out, airspeed_topic):
    report = {}
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        report["subprotocol"] = ws.subprotocol
        c = Client(ws)
        await c.hello()
        report["server_info"] = c.info
        report["channels"] = [{k: ch[k] for k in ("topic", "encoding", "schemaName", "schemaEncoding")} | {"schema_len": len(ch["schema"])} for ch in c.channels.values()]
        report["services"] = sorted(c.services)
        surfaces = c.info["metadata"]["surfaces"].split(",")
        surface = surfaces[0]
        await c.subscribe({f"/{surface}/state", f"/{surface}/flutter_status", f"/{surface}/lco_flag", "/diagnostics"})
        await c.pump(2.0)
        st = c.received.get(f"/{surface}/state", [])
        report["states_in_2s"] = len(st)
        report["first_state"] = {k: getattr(st[0][1], k) for k in ("step", "true_airspeed_m_s", "pitch_rad")} if st else None
        report["statuses_in_2s"] = len(c.received.get(f"/{surface}/flutter_status", []))
        report["flags_in_2s"] = len(c.received.get(f"/{surface}/lco_flag", []))
        report["status_state"] = c.received[f"/{surface}/flutter_status"][-1][1].state if c.received.get(f"/{surface}/flutter_status") else None

        # Client publish: an airspeed in CDR; the node flies it.
        await ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": 1, "topic": airspeed_topic, "encoding": "cdr", "schemaName": "freeplay_msgs/msg/Airspeed"},
            {"id": 2, "topic": airspeed_topic, "encoding": "json", "schemaName": "freeplay_msgs/msg/Airspeed"},
            {"id": 3, "topic": "/not/an/input", "encoding": "cdr", "schemaName": "std_msgs/msg/Bool"}]}))
        await ws.send(b"\x01" + struct.pack("<I", 1) + airspeed_cdr(42.0))
        took = await c.pump(3.0, until=lambda: 42.0 in state_airspeeds(c, surface))
        report["airspeed_42_taken"] = took
        # A NaN: refused, counted, and the node flies on at 42.
        rejected_before = [diag_value(m, "inputs_rejected") for _, m in c.received.get("/diagnostics", [])]
        await ws.send(b"\x01" + struct.pack("<I", 1) + airspeed_cdr(float("nan")))
        await c.pump(2.5, until=lambda: any(diag_value(m, "inputs_rejected") not in (None, "0") for _, m in c.received.get("/diagnostics", [])))
        await c.pump(0.3)
        speeds = state_airspeeds(c, surface)
        report["nan_published_after"] = len(speeds)
        report["airspeeds_after_nan"] = sorted(set(speeds[-20:]))
        report["any_nan_state"] = any(math.isnan(v) for v in speeds)
        report["inputs_rejected"] = [diag_value(m, "inputs_rejected") for _, m in c.received.get("/diagnostics", [])][-1:]
        report["rejected_before"] = rejected_before[-1:]
        report["rejected_not_finite"] = [diag_value(m, "rejected_airspeed_not_finite") for _, m in c.received.get("/diagnostics", [])][-1:]
        # The same in JSON.
        await ws.send(b"\x01" + struct.pack("<I", 2) + json.dumps({"true_airspeed_m_s": 44.0}).encode())
        report["airspeed_44_json_taken"] = await c.pump(3.0, until=lambda: 44.0 in state_airspeeds(c, surface))
        report["not_an_input_warning"] = [t["message"] for t in c.texts_with("status") if "/not/an/input" in t["message"]]
        report["view_keys"] = sorted(kv.key for _, m in c.received.get("/diagnostics", [])[-1:] for s in m.status for kv in s.values if kv.key.startswith("view_"))

        # Parameters: all of them, then a set that works and one that is refused.
        await ws.send(json.dumps({"op": "getParameters", "parameterNames": [], "id": "all"}))
        await c.pump(3.0, until=lambda: c.texts_with("parameterValues", id="all"))
        got = c.texts_with("parameterValues", id="all")
        report["parameters"] = {p["name"]: p.get("value") for p in got[0]["parameters"]} if got else {}
        await ws.send(json.dumps({"op": "subscribeParameterUpdates", "parameterNames": ["state_decimation"]}))
        await ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": "state_decimation", "value": 2}], "id": "set1"}))
        await c.pump(3.0, until=lambda: c.texts_with("parameterValues", id="set1"))
        s1 = c.texts_with("parameterValues", id="set1")
        report["set_state_decimation"] = {p["name"]: p.get("value") for p in s1[0]["parameters"]} if s1 else None
        await ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": "status_rate_hz", "value": -1}], "id": "set2"}))
        await c.pump(3.0, until=lambda: c.texts_with("parameterValues", id="set2"))
        s2 = c.texts_with("parameterValues", id="set2")
        report["set_bad_status_rate"] = {p["name"]: p.get("value") for p in s2[0]["parameters"]} if s2 else None
        report["refusals"] = [t["message"] for t in c.texts_with("status") if "refused" in t["message"]]

        # The reset service, request in CDR (an empty request: one padding byte).
        reset = c.services.get(f"/{surface}/reset")
        report["reset_service"] = reset is not None and {"type": reset["type"], "request_schema_name": reset["request"]["schemaName"]}
        if reset:
            before = len(c.received.get(f"/{surface}/state", []))
            enc = b"cdr"
            await ws.send(b"\x02" + struct.pack("<III", reset["id"], 7, len(enc)) + enc + b"\x00\x01\x00\x00\x00")
            await c.pump(3.0, until=lambda: c.service_responses)
            if c.service_responses:
                service, call, encoding, payload = c.service_responses[0]
                # Trigger_Response: bool success, string message.
                success = payload[4] != 0
                (n,) = struct.unpack_from("<I", payload, 8)
                report["reset_response"] = {"call": call, "encoding": encoding, "success": success, "message": payload[12:12 + n - 1].decode()}
            await c.pump(1.0)
            report["steps_after_reset"] = [m.step for _, m in c.received.get(f"/{surface}/state", [])[before:]][:3]
            report["pitch_after_reset"] = [m.pitch_rad for _, m in c.received.get(f"/{surface}/state", [])[before:]][:3]
        report["parameter_update"] = [t["parameters"] for t in c.texts_with("parameterValues") if "id" not in t]
        report["binary_ops"] = c.binary_ops
    with open(out, "w") as f:
        json.dump(report, f, indent=1, default=str)


async def replay(url, out):
    """A served recording: states flow, pause stops them, speed changes them."""
    report = {}
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        c = Client(ws)
        await c.hello()
        report["server_info"] = c.info
        surface = c.info["metadata"]["surfaces"].split(",")[0]
        topic = f"/{surface}/state"
        await c.subscribe({topic})
        await c.pump(2.0)
        report["states_playing"] = len(c.received.get(topic, []))
        report["time_messages"] = c.binary_ops.get(2, 0)
        await ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": "playback.paused", "value": True}], "id": "pause"}))
        await c.pump(2.0, until=lambda: c.texts_with("parameterValues", id="pause"))
        await c.pump(0.5)
        n = len(c.received.get(topic, []))
        await c.pump(1.5)
        report["states_while_paused"] = len(c.received.get(topic, [])) - n
        pause = c.texts_with("parameterValues", id="pause")
        report["pause_reply"] = {p["name"]: p.get("value") for p in pause[0]["parameters"]} if pause else None
        sim = [m.sim_time_s for _, m in c.received.get(topic, [])]
        await ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": "playback.paused", "value": False}, {"name": "playback.speed", "value": 4}], "id": "fast"}))
        t_before = sim[-1] if sim else 0
        w0 = time.monotonic()
        await c.pump(2.0)
        sim = [m.sim_time_s for _, m in c.received.get(topic, [])]
        report["run_s_per_wall_s_at_speed_4"] = (sim[-1] - t_before) / (time.monotonic() - w0) if sim else None
    with open(out, "w") as f:
        json.dump(report, f, indent=1, default=str)


async def slow(url, out, seconds, read_hz):
    """Subscribes to everything, reads `read_hz` messages a second through a
    small socket buffer, and reports what arrived."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    host, port = url.split("//")[1].split(":")
    sock.connect((host, int(port.strip("/"))))
    report = {}
    async with websockets.connect(url, sock=sock, subprotocols=[SUBPROTOCOL], max_size=None, max_queue=4) as ws:
        c = Client(ws)
        await c.hello()
        await c.subscribe({ch["topic"] for ch in c.channels.values()})
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            try:
                m = await asyncio.wait_for(ws.recv(), 1.0)
            except asyncio.TimeoutError:
                continue
            if isinstance(m, bytes):
                c.on_binary(m)
            await asyncio.sleep(1.0 / read_hz)
        report["seconds"] = time.monotonic() - t0
        per_topic = {t: len(v) for t, v in c.received.items()}
        report["received"] = per_topic
        status_steps = {t: [m.step for _, m in v] for t, v in c.received.items() if t.endswith("/flutter_status")}
        report["status_steps"] = status_steps
        diags = c.received.get("/diagnostics", [])
        report["last_diagnostics"] = {kv.key: kv.value for kv in diags[-1][1].status[0].values} if diags else {}
    with open(out, "w") as f:
        json.dump(report, f, indent=1, default=str)


async def read(url, out, seconds):
    """Subscribes to everything and reads as fast as it can."""
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        c = Client(ws)
        await c.hello()
        await c.subscribe({ch["topic"] for ch in c.channels.values()})
        await c.pump(seconds)
    with open(out, "w") as f:
        json.dump({"received": {t: len(v) for t, v in c.received.items()}}, f)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=["session", "slow", "replay", "read"])
    p.add_argument("url")
    p.add_argument("--out", required=True)
    p.add_argument("--airspeed-topic", default="/air_data/airspeed")
    p.add_argument("--seconds", type=float, default=10)
    p.add_argument("--read-hz", type=float, default=50)
    a = p.parse_args()
    if a.mode == "session":
        asyncio.run(asyncio.wait_for(session(a.url, a.out, a.airspeed_topic), 60))
    elif a.mode == "read":
        asyncio.run(read(a.url, a.out, a.seconds))
    elif a.mode == "replay":
        asyncio.run(asyncio.wait_for(replay(a.url, a.out), 60))
    else:
        asyncio.run(asyncio.wait_for(slow(a.url, a.out, a.seconds, a.read_hz), a.seconds + 30))


if __name__ == "__main__":
    main()
