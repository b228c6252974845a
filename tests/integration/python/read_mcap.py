"""Reads an MCAP file of `softarm export --mcap` with the `mcap` PyPI package and prints one
JSON object: per topic, its schema's name and encoding, the message encoding, the number of
messages, and the first message (its log time, publish time, sequence and decoded JSON data).

Usage: python3 read_mcap.py FILE
"""

import json
import sys

from mcap.reader import make_reader


def main() -> None:
    topics = {}
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            t = topics.get(channel.topic)
            if t is None:
                t = {
                    "schema_name": schema.name if schema else None,
                    "schema_encoding": schema.encoding if schema else None,
                    "schema": json.loads(schema.data) if schema else None,
                    "message_encoding": channel.message_encoding,
                    "count": 0,
                    "first": {
                        "log_time": message.log_time,
                        "publish_time": message.publish_time,
                        "sequence": message.sequence,
                        "data": json.loads(message.data),
                    },
                }
                topics[channel.topic] = t
            t["count"] += 1
    print(json.dumps(topics))


if __name__ == "__main__":
    main()
