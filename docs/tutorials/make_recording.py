"""Make a stand-in for a recording of the real platform from a flatfloor log.

A platform's recording has what its motion capture saw and what its controller asked for,
not the truth: this keeps, of a run's ``log.mcap``, the topics such a recording has
(``/mocap/pose``, ``/controller/reference``, ``/cmd/thrusters``, ``/cmd/wheel``) and drops
the rest (the truth, the estimate, the plant's statistics, the metadata). The recording
starts at the first motion-capture sample, as a recorder started with the motion capture
does.

    python docs/tutorials/make_recording.py out/platform/log.mcap out/recording.mcap
"""

import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer

KEEP = ("/mocap/pose", "/controller/reference", "/cmd/thrusters", "/cmd/wheel")

source, target = Path(sys.argv[1]), Path(sys.argv[2])
target.parent.mkdir(parents=True, exist_ok=True)
with source.open("rb") as f, target.open("wb") as g:
    writer = Writer(g)
    writer.start(profile="ros2", library="a platform's recorder")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    count = 0
    start = None  # the log time of the first motion-capture sample
    for schema, channel, message in make_reader(f).iter_messages(topics=list(KEEP)):
        if start is None and channel.topic == "/mocap/pose":
            start = message.log_time
        if start is None or message.log_time < start:
            continue
        if schema.id not in schemas:
            schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                        schema.data)
        if channel.id not in channels:
            channels[channel.id] = writer.register_channel(
                channel.topic, channel.message_encoding, schemas[schema.id])
        writer.add_message(channels[channel.id], message.log_time, message.data,
                           message.publish_time)
        count += 1
    writer.finish()
print(f"wrote {target}: {count} messages on {len(channels)} topics")
