#!/usr/bin/env python3
"""Independent reader of freeplay recordings for tests/record.rs and
tests/interop.rs: the PyPI `mcap` reader with the `mcap-ros2-support`
decoder (no freeplay code). Writes one JSON report.

  mcap_reader.py decode FILE --out JSON    seeking reader: summary, index,
                                           every message of every channel decoded
  mcap_reader.py recover FILE --out JSON   a file cut short (SIGKILL): the
                                           non-seeking reader, up to the cut
"""
import argparse
import json
import math

from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory


def plain(value):
    """A decoded ROS 2 message as JSON-able data (NaN kept as a string)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, (int, str, bool)) or value is None:
        return value
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    slots = getattr(value, "__slots__", None)
    if slots:
        return {k: plain(getattr(value, k)) for k in slots}
    return {k: plain(v) for k, v in vars(value).items() if not k.startswith("_")}


def collect(messages, report):
    for schema, channel, message, decoded in messages:
        topic = channel.topic
        report["channels"][topic] = report["channels"].get(topic, 0) + 1
        report["schemas"][topic] = schema.name
        report["encodings"][topic] = [schema.encoding, channel.message_encoding]
        report["qos"][topic] = "offered_qos_profiles" in channel.metadata
        report.setdefault("type_hashes", {})[topic] = channel.metadata.get("topic_type_hash")
        if topic.endswith("/state"):
            d = plain(decoded)
            d["topic"] = topic
            d["publish_time"] = message.publish_time
            d["log_time"] = message.log_time
            report["states"].append(d)
        elif topic == "/air_data/airspeed":
            report["airspeeds_received"].append(plain(decoded.true_airspeed_m_s))
        elif topic.endswith("/flutter_status"):
            report["statuses"] += 1
        elif topic == "/freeplay/input_events":
            report["input_events"].append(plain(decoded))
        report["decoded"] += 1


def main():
    p = argparse.ArgumentParser()
    p.add_argument("mode", choices=["decode", "recover"])
    p.add_argument("file")
    p.add_argument("--out", required=True)
    a = p.parse_args()
    report = {"channels": {}, "schemas": {}, "encodings": {}, "qos": {}, "states": [], "airspeeds_received": [], "statuses": 0, "input_events": [], "decoded": 0, "error": None}
    with open(a.file, "rb") as f:
        if a.mode == "decode":
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            header = reader.get_header()
            report["profile"] = header.profile
            summary = reader.get_summary()
            report["summary"] = None if summary is None else {
                "message_count": summary.statistics.message_count if summary.statistics else None,
                "channel_message_counts": {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()} if summary.statistics else {},
                "chunk_indexes": len(summary.chunk_indexes),
                "metadata_indexes": [m.name for m in summary.metadata_indexes.values()] if isinstance(summary.metadata_indexes, dict) else [m.name for m in summary.metadata_indexes],
            }
            report["metadata"] = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            collect(reader.iter_decoded_messages(log_time_order=False), report)
        else:
            reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()])
            try:
                collect(reader.iter_decoded_messages(log_time_order=False), report)
            except Exception as e:  # the cut: everything before it was yielded
                report["error"] = f"{type(e).__name__}: {e}"
    with open(a.out, "w") as f:
        json.dump(report, f)


if __name__ == "__main__":
    main()
