#!/usr/bin/env python3
"""An independent rmw_zenoh service client for tests/zenoh.rs: the
`eclipse-zenoh` package calling the node's services the way rmw_zenoh_cpp
does, with no ROS installation. It is the router too (a session in router
mode on --endpoint, standing in for rmw_zenohd), then a peer session that

- finds each service by its liveliness token (`SS`);
- calls it with `get` on `<domain>/<service>/<pkg>::srv::dds_::<Srv>_/<hash>`,
  a hash freeplay never computed (as a Jazzy client's own would be), the
  request's CDR as payload and rmw_zenoh's attachment (sequence number,
  timestamp, gid);
- checks that each reply's attachment carries the request's sequence
  number and gid back (how rmw_zenoh matches a reply to its call);
- listens on `/parameter_events` by key expression and decodes them.

It makes the calls param_client.py makes over DDS (list, get, types,
describe, reset between two stretches of states, set, set atomically, get
again), then two bad ones: a request that is no request of its type, and
one without an attachment. Everything goes into one JSON file (--out).
"""
import argparse
import hashlib
import json
import os
import sys
import threading
import time

import zenoh
from zenoh.ext import Int64, UInt8, z_serialize

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cyclone_peer import AeroelasticState  # noqa: E402
from param_client import SERVICES, ParameterEvent, plain, read_parameters, service_types, set_parameters, types  # noqa: E402
from zenoh_peer import STATE_TYPE, local_config  # noqa: E402

# Not freeplay's: the queryables must answer a client whatever hash it has.
HASH = "RIHS01_" + hashlib.sha256(b"a Jazzy client's service hash").hexdigest()


class Client:
    """Calls one service over Zenoh; checks the reply's attachment."""

    seq = 0
    gid = bytes(range(16))

    def __init__(self, session, domain, service, srv, request_fields, response_fields):
        self.Request, self.Response = service_types(srv, request_fields, response_fields, header=False)
        pkg, name = srv.split("/")
        self.session, self.service = session, service
        self.key = f"{domain}/{service}/{pkg}::srv::dds_::{name}_/{HASH}"

    def raw(self, payload, attach=True, timeout=10.0):
        """The reply to `payload`: (response bytes or None, error text or None, attachment ok)."""
        Client.seq += 1
        seq = Client.seq
        attachment = z_serialize((Int64(seq), Int64(time.time_ns()), tuple(UInt8(b) for b in Client.gid))) if attach else None
        for reply in self.session.get(self.key, payload=payload, attachment=attachment, timeout=timeout):
            if reply.ok is None:
                return None, bytes(reply.err.payload.to_bytes()).decode(), None
            a = bytes(reply.ok.attachment.to_bytes()) if reply.ok.attachment is not None else b""
            matched = len(a) == 32 and int.from_bytes(a[:8], "little", signed=True) == seq and a[16:] == Client.gid
            return bytes(reply.ok.payload.to_bytes()), None, matched
        raise TimeoutError(f"no reply from {self.service} within {timeout} s")

    def call(self, **fields):
        data, error, matched = self.raw(self.Request(**fields).serialize())
        if error is not None:
            raise RuntimeError(f"{self.service}: {error}")
        if not matched:
            raise RuntimeError(f"{self.service}: the reply's attachment does not carry the request's sequence number and gid")
        return self.Response.deserialize(data)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--endpoint", required=True)
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--node", default="freeplay")
    p.add_argument("--surface", default="stabilator")
    p.add_argument("--discover", type=float, default=30.0)
    p.add_argument("--ready-file")
    p.add_argument("--out", required=True)
    a = p.parse_args()
    zenoh.init_log_from_env_or("error")
    router = zenoh.open(local_config("router", listen=[a.endpoint]))
    if a.ready_file:
        open(a.ready_file, "w").write("ready\n")
    session = zenoh.open(local_config("peer", connect=[a.endpoint], listen=["tcp/127.0.0.1:0"]))
    lock, states = threading.Lock(), []
    phase = ["before"]

    def on_state(sample):
        s = AeroelasticState.deserialize(bytes(sample.payload.to_bytes()))
        with lock:
            states.append({"phase": phase[0], "step": s.step, "pitch": s.pitch_rad, "received": time.monotonic()})

    sub = session.declare_subscriber(f"{a.domain}/{a.surface}/state/{STATE_TYPE}/*", on_state)
    # /parameter_events, under any hash (the test checks the key's).
    events, event_keys = [], set()

    def on_event(sample):
        e = ParameterEvent.deserialize(bytes(sample.payload.to_bytes()))
        with lock:
            event_keys.add(str(sample.key_expr))
            events.append({"node": e.node, "changed": [(p.name, plain(p.value)) for p in e.changed_parameters],
                           "new": len(e.new_parameters), "deleted": len(e.deleted_parameters)})

    events_sub = session.declare_subscriber(f"{a.domain}/parameter_events/rcl_interfaces::msg::dds_::ParameterEvent_/*", on_event)
    clients = {name: Client(session, a.domain, f"{a.node}/{name}", *spec) for name, spec in SERVICES.items()}
    reset = Client(session, a.domain, f"{a.surface}/reset", "std_srvs/Trigger", {"structure_needs_at_least_one_member": types.uint8},
                   {"success": bool, "message": str})
    # The services, by their tokens.
    wanted = {f"%{a.node}%{name}" for name in SERVICES} | {f"%{a.surface}%reset"}
    tokens = set()
    end = time.monotonic() + a.discover
    while time.monotonic() < end and not (wanted <= {t.split("/")[9] for t in tokens if len(t.split("/")) > 9 and t.split("/")[5] == "SS"} and states):
        for reply in session.liveliness().get(f"@ros2_lv/{a.domain}/**", timeout=1.0):
            if reply.ok is not None:
                tokens.add(str(reply.ok.key_expr))
        time.sleep(0.1)
    out = {"tokens": sorted(tokens)}
    if not states:
        sys.exit(f"no states within {a.discover} s")
    out.update(read_parameters(clients, a.surface))
    time.sleep(1.0)
    # States that arrive while the call is out may already come from the
    # reset section (it takes effect at a step boundary, before the reply):
    # they belong to neither side.
    phase[0] = "during_reset"
    r = reset.call(structure_needs_at_least_one_member=0)
    phase[0] = "after_reset"
    out["reset"] = {"success": r.success, "message": r.message}
    time.sleep(1.0)
    set_at = [None]

    def after_set():
        phase[0], set_at[0] = "after_set", time.monotonic()

    out.update(set_parameters(clients, a.surface, after_set))
    time.sleep(1.5)
    # Two bad requests: each answered with an error, and the node goes on.
    _, out["malformed_error"], _ = clients["get_parameters"].raw(b"\x00\x01\x00\x00\xff")
    _, out["unattached_error"], _ = clients["list_parameters"].raw(clients["list_parameters"].Request(prefixes=[], depth=0).serialize(), attach=False)
    out["get_last"] = [plain(v) for v in clients["get_parameters"].call(names=["state_decimation"]).values]
    sub.undeclare()
    events_sub.undeclare()
    with lock:
        # A copy: a state whose callback was already under way when the
        # subscriber went may still be appended after this.
        out["states"] = [dict(s, after_set_s=s["received"] - set_at[0]) for s in states]
        for s in out["states"]:
            del s["received"]
        out["events"], out["event_keys"] = events, sorted(event_keys)
    with open(a.out, "w") as f:
        json.dump(out, f)
    session.close()
    router.close()


if __name__ == "__main__":
    main()
