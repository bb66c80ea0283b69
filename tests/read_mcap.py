#!/usr/bin/env python3
"""An independent reader of snapcell's MCAP recordings, for the tests.

Reads FILE with Foxglove's `mcap` package (PyPI; not the Rust crate the
logger writes with) and prints a JSON summary on stdout: the metadata, each
channel's schema and encodings, and the decoded messages the tests compare
with what they saw on the wire. `--lenient` reads a file that was never
finished (no summary, perhaps a torn last record), as a crashed logger
leaves it; only a torn end is tolerated (reported as "torn"), any other
damage fails.

    python3 -m pip install mcap==1.6.0
"""

import json
import sys

try:
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.exceptions import EndOfFile
except ImportError:
    sys.exit("the Python package 'mcap' is missing: python3 -m pip install mcap==1.6.0")


def records(path, lenient):
    with open(path, "rb") as f:
        if not lenient:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                sys.exit(f"{path}: no summary (an unfinished file)")
            yield ("summary", summary)
            for m in reader.iter_metadata():
                yield ("metadata", m)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                yield ("message", (schema, channel, message))
            return
        schemas, channels = {}, {}
        try:
            for r in StreamReader(f, skip_magic=False).records:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Metadata):
                    yield ("metadata", r)
                elif isinstance(r, Message):
                    ch = channels[r.channel_id]
                    yield ("message", (schemas[ch.schema_id], ch, r))
        except EndOfFile:  # a torn end: everything before it counts
            yield ("torn", "EndOfFile")


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    lenient = "--lenient" in sys.argv
    if len(args) != 1:
        sys.exit("usage: read_mcap.py [--lenient] FILE")
    out = {"metadata": {}, "channels": {}, "messages": {}, "torn": None}
    for kind, r in records(args[0], lenient):
        if kind == "summary":
            out["statistics"] = {
                "message_count": r.statistics.message_count,
                "chunk_count": r.statistics.chunk_count,
                "channel_message_counts": {
                    r.channels[k].topic: v
                    for k, v in r.statistics.channel_message_counts.items()
                },
            }
        elif kind == "metadata":
            out["metadata"][r.name] = dict(r.metadata)
        elif kind == "torn":
            out["torn"] = r
        else:
            schema, channel, message = r
            out["channels"][channel.topic] = {
                "schema": schema.name,
                "schema_encoding": schema.encoding,
                "message_encoding": channel.message_encoding,
                "schema_keys": sorted(json.loads(schema.data)["properties"].keys()),
                "schema_data": schema.data.decode("utf-8"),
            }
            body = json.loads(message.data)
            body["_log_time"] = message.log_time
            body["_sequence"] = message.sequence
            out["messages"].setdefault(channel.topic, []).append(body)
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
