#!/usr/bin/env python3
"""Reads a freeplay recording the way rosbag2 tooling does, with `rosbags`
(PyPI: an independent, pure-Python rosbag2 implementation; no freeplay
code), for tests/record.rs. Writes one JSON report.

  rosbag2_reader.py BAG_DIR --msgs msgs/msg --out JSON

- the bag directory through rosbags' Reader (metadata.yaml, version and
  storage plugin, per-topic counts and QoS, every message, the states
  decoded with the freeplay_msgs types registered from their .msg files);
- each part's `rosbag2` metadata record (what rosbag2's MCAP storage plugin
  reads), parsed as YAML with ruamel, against the part's own summary.
"""
import argparse
import json
from collections import defaultdict
from pathlib import Path

from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("bag")
    p.add_argument("--msgs", required=True, help="the freeplay_msgs .msg directory")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    bag = Path(args.bag)

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for msg in sorted(Path(args.msgs).glob("*.msg")):
        types.update(get_types_from_msg(msg.read_text(), f"freeplay_msgs/msg/{msg.stem}"))
    typestore.register(types)

    yaml = YAML(typ="safe")
    metadata = yaml.load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    report = {"version": metadata["version"], "files": metadata["relative_file_paths"], "connections": {}, "read": {}, "steps": [], "pitch_finite": True}
    with Reader(bag) as reader:
        report["message_count"] = reader.message_count
        for c in reader.connections:
            qos = c.ext.offered_qos_profiles
            report["connections"][c.topic] = {
                "type": c.msgtype, "count": c.msgcount, "qos_profiles": len(qos),
                "reliability": qos[0].reliability.value if qos else None,
                "durability": qos[0].durability.value if qos else None,
            }
        read = defaultdict(int)
        for connection, _timestamp, raw in reader.messages():
            read[connection.topic] += 1
            if connection.topic.endswith("/state"):
                state = typestore.deserialize_cdr(raw, connection.msgtype)
                report["steps"].append(state.step)
                report["pitch_finite"] &= state.pitch_rad == state.pitch_rad
        report["read"] = dict(read)

    report["records"] = {}
    for name in metadata["relative_file_paths"]:
        with open(bag / name, "rb") as f:
            r = make_reader(f)
            summary = r.get_summary()
            records = [m for m in r.iter_metadata() if m.name == "rosbag2"]
            inner = yaml.load(records[0].metadata["serialized_metadata"]) if records else None
            report["records"][name] = {
                "count": len(records),
                "relative_file_paths": inner and inner["relative_file_paths"],
                "message_count": inner and inner["message_count"],
                "summary_message_count": summary.statistics.message_count,
            }
    with open(args.out, "w") as f:
        json.dump(report, f)


if __name__ == "__main__":
    main()
