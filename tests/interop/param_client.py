#!/usr/bin/env python3
"""An independent ROS 2 service client for tests/services.rs: Eclipse
Cyclone DDS speaking what rmw_cyclonedds puts on the wire for a service
call, with no ROS installation. The request topic is
rq/<service>Request and the reply topic rr/<service>Reply, with the types
<pkg>::srv::dds_::<Srv>_Request_ / _Response_. rmw_cyclonedds puts its
request header (the client's 64-bit GUID part, then a 64-bit sequence
number) in front of the request's fields; the reply carries the same
header back.

What `ros2 param` does, in order: list, get, describe and type the node's
parameters; set some (valid, refused, of the wrong type); set two
atomically (one refused, so neither may change); get them again; reset
/stabilator/reset. It records every reply, the /parameter_events it sees
and the states around the reset into one JSON file (--out).

Confine it to loopback with CYCLONEDDS_URI (the test sets it).
"""
import argparse
import json
import os
import random
import sys
import time
import types as pytypes
from dataclasses import dataclass

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cyclone_peer import AeroelasticState, Time, real  # noqa: E402

import cyclonedds.idl.types as types  # noqa: E402
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl import annotations as annotate  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

RCL = "rcl_interfaces::"


@dataclass
@annotate.final
class ParameterValue(IdlStruct, typename=RCL + "msg::dds_::ParameterValue_"):
    type: types.uint8
    bool_value: bool
    integer_value: types.int64
    double_value: types.float64
    string_value: str
    byte_array_value: types.sequence[types.uint8]
    bool_array_value: types.sequence[bool]
    integer_array_value: types.sequence[types.int64]
    double_array_value: types.sequence[types.float64]
    string_array_value: types.sequence[str]


def value(v):
    """A ParameterValue of a Python value (bool, int, float)."""
    p = ParameterValue(0, False, 0, 0.0, "", [], [], [], [], [])
    if isinstance(v, bool):
        p.type, p.bool_value = 1, v
    elif isinstance(v, int):
        p.type, p.integer_value = 2, v
    elif isinstance(v, float):
        p.type, p.double_value = 3, v
    return p


def plain(p):
    return {0: None, 1: p.bool_value, 2: p.integer_value, 3: p.double_value}.get(p.type, "unsupported")


@dataclass
@annotate.final
class Parameter(IdlStruct, typename=RCL + "msg::dds_::Parameter_"):
    name: str
    value: ParameterValue


@dataclass
@annotate.final
class FloatingPointRange(IdlStruct, typename=RCL + "msg::dds_::FloatingPointRange_"):
    from_value: types.float64
    to_value: types.float64
    step: types.float64


@dataclass
@annotate.final
class IntegerRange(IdlStruct, typename=RCL + "msg::dds_::IntegerRange_"):
    from_value: types.int64
    to_value: types.int64
    step: types.uint64


@dataclass
@annotate.final
class ParameterDescriptor(IdlStruct, typename=RCL + "msg::dds_::ParameterDescriptor_"):
    name: str
    type: types.uint8
    description: str
    additional_constraints: str
    read_only: bool
    dynamic_typing: bool
    floating_point_range: types.sequence[FloatingPointRange, 1]
    integer_range: types.sequence[IntegerRange, 1]


@dataclass
@annotate.final
class SetParametersResult(IdlStruct, typename=RCL + "msg::dds_::SetParametersResult_"):
    successful: bool
    reason: str


@dataclass
@annotate.final
class ParameterEvent(IdlStruct, typename=RCL + "msg::dds_::ParameterEvent_"):
    stamp: Time
    node: str
    new_parameters: types.sequence[Parameter]
    changed_parameters: types.sequence[Parameter]
    deleted_parameters: types.sequence[Parameter]


# Requests and replies: rmw_cyclonedds' header first (client_guid,
# sequence_number); with header=False the plain types (rmw_zenoh's payload).
def service_types(srv, request_fields, response_fields, header=True):
    pkg, name = srv.split("/")
    full = f"{pkg}::srv::dds_::{name}"
    return (make_typed(full, "Request", request_fields, header), make_typed(full, "Response", response_fields, header))


def make_typed(full, suffix, fields, header=True):
    annotations = {"client_guid": types.uint64, "sequence_number": types.int64} if header else {}
    annotations.update(fields)
    def body(ns):
        ns["__annotations__"] = annotations
        ns["__module__"] = __name__

    # As a class statement would: the metaclass takes the typename.
    cls = pytypes.new_class(f"{full.split('::')[-1]}_{suffix}", (IdlStruct,), {"typename": f"{full}_{suffix}_"}, body)
    return annotate.final(dataclass(cls))


SERVICES = {
    "list_parameters": ("rcl_interfaces/ListParameters", {"prefixes": types.sequence[str], "depth": types.uint64},
                        {"names": types.sequence[str], "result_prefixes": types.sequence[str]}),
    "get_parameters": ("rcl_interfaces/GetParameters", {"names": types.sequence[str]}, {"values": types.sequence[ParameterValue]}),
    "get_parameter_types": ("rcl_interfaces/GetParameterTypes", {"names": types.sequence[str]}, {"types": types.sequence[types.uint8]}),
    "describe_parameters": ("rcl_interfaces/DescribeParameters", {"names": types.sequence[str]},
                            {"descriptors": types.sequence[ParameterDescriptor]}),
    "set_parameters": ("rcl_interfaces/SetParameters", {"parameters": types.sequence[Parameter]},
                       {"results": types.sequence[SetParametersResult]}),
    "set_parameters_atomically": ("rcl_interfaces/SetParametersAtomically", {"parameters": types.sequence[Parameter]},
                                  {"result": SetParametersResult}),
}


class Client:
    """One service: a request writer and a reply reader, matched before use."""

    seq = 0

    def __init__(self, dp, service, srv, request_fields, response_fields, guid):
        self.Request, self.Response = service_types(srv, request_fields, response_fields)
        qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile, Policy.History.KeepLast(10))
        self.writer = DataWriter(dp, Topic(dp, f"rq/{service}Request", self.Request), qos=qos)
        self.reader = DataReader(dp, Topic(dp, f"rr/{service}Reply", self.Response), qos=qos)
        self.service, self.guid = service, guid

    def matched(self):
        return len(self.writer.get_matched_subscriptions()) > 0 and len(self.reader.get_matched_publications()) > 0

    def call(self, timeout=10.0, **fields):
        Client.seq += 1
        seq = Client.seq
        self.writer.write(self.Request(client_guid=self.guid, sequence_number=seq, **fields))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for r in self.reader.take(N=100):
                if isinstance(r, self.Response) and r.client_guid == self.guid and r.sequence_number == seq:
                    return r
            time.sleep(0.005)
        raise TimeoutError(f"no reply from {self.service} within {timeout} s")


def read_parameters(clients, surface):
    """What `ros2 param list/get/describe` ask: list, get, types, describe.
    `clients` maps a service name to anything with `call(**fields)`."""
    r = clients["list_parameters"].call(prefixes=[], depth=0)
    asked = [f"{surface}.detector.hysteresis_rad", f"{surface}.stiffness.delta_deg", "state_decimation", "use_sim_time", "nosuch"]
    return {
        "list": {"names": list(r.names), "prefixes": list(r.result_prefixes)},
        "get": [plain(v) for v in clients["get_parameters"].call(names=asked).values],
        "types": list(clients["get_parameter_types"].call(names=asked).types),
        "describe": [{"name": d.name, "type": d.type, "description": d.description, "read_only": d.read_only}
                     for d in clients["describe_parameters"].call(names=[f"{surface}.stiffness.delta_deg", "use_sim_time"]).descriptors],
    }


def set_parameters(clients, surface, after_set):
    """Sets (valid, refused, of the wrong type), an atomic set with one bad
    value, and a get of them all after; `after_set()` is called once the
    first set is answered."""
    r = clients["set_parameters"].call(parameters=[
        Parameter("state_decimation", value(5)),
        Parameter(f"{surface}.detector.max_period", value(50)),
        Parameter(f"{surface}.stiffness.delta_deg", value(0.5)),
        Parameter(f"{surface}.detector.hysteresis_rad", value(1)),
    ])
    after_set()
    out = {"set": [{"successful": x.successful, "reason": x.reason} for x in r.results]}
    r = clients["set_parameters_atomically"].call(parameters=[Parameter("status_rate_hz", value(20.0)), Parameter("divergence_limit_rad", value(-1.0))])
    out["set_atomically"] = {"successful": r.result.successful, "reason": r.result.reason}
    out["get_after"] = [plain(v) for v in clients["get_parameters"].call(
        names=["state_decimation", f"{surface}.detector.max_period", f"{surface}.stiffness.delta_deg", "status_rate_hz", "divergence_limit_rad"]).values]
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--node", default="freeplay")
    p.add_argument("--surface", default="stabilator")
    p.add_argument("--discover", type=float, default=30.0)
    p.add_argument("--out", required=True)
    args = p.parse_args()

    dp = DomainParticipant(args.domain)
    guid = random.getrandbits(63)
    clients = {name: Client(dp, f"{args.node}/{name}", *spec, guid) for name, spec in SERVICES.items()}
    reset = Client(dp, f"{args.surface}/reset", "std_srvs/Trigger", {"structure_needs_at_least_one_member": types.uint8},
                   {"success": bool, "message": str}, guid)
    events = DataReader(dp, Topic(dp, "rt/parameter_events", ParameterEvent),
                        qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(1000)))
    states_reader = DataReader(dp, Topic(dp, f"rt/{args.surface}/state", AeroelasticState),
                               qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10000)))
    states = []

    def drain_states(phase):
        for m in real(states_reader.take(N=10000)):
            states.append({"phase": phase, "step": m.step, "pitch": m.pitch_rad, "received": time.monotonic()})

    end = time.monotonic() + args.discover
    while time.monotonic() < end and not (all(c.matched() for c in clients.values()) and reset.matched() and states):
        drain_states("before")
        time.sleep(0.01)
    if not (all(c.matched() for c in clients.values()) and reset.matched()):
        sys.exit(f"the node's services were not discovered within {args.discover} s")
    out = {}
    # Let the response side match too (our readers to their writers, seen from the node).
    time.sleep(0.5)
    out.update(read_parameters(clients, args.surface))

    # The reset, between two stretches of states.
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        drain_states("before")
        time.sleep(0.01)
    r = reset.call(structure_needs_at_least_one_member=0)
    out["reset"] = {"success": r.success, "message": r.message}
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        drain_states("after_reset")
        time.sleep(0.01)

    set_at = [0.0]
    out.update(set_parameters(clients, args.surface, lambda: set_at.__setitem__(0, time.monotonic())))
    t_end = time.monotonic() + 1.5
    while time.monotonic() < t_end:
        drain_states("after_set")
        time.sleep(0.01)
    for s in states:
        s["after_set_s"] = s.pop("received") - set_at[0]
    out["states"] = states
    out["events"] = [{"node": e.node, "changed": [(p.name, plain(p.value)) for p in e.changed_parameters],
                      "new": len(e.new_parameters), "deleted": len(e.deleted_parameters)} for e in events.take(N=1000) if isinstance(e, ParameterEvent)]
    with open(args.out, "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
