"""Reading the logs the way other tools do: the mcap library's reader and, for ROS 1 channels,
mcap-ros1-support's decoder (genpy messages), independent of sitl_common.mcap_log's reader. A
test that reads through here checks our writer and record encoding as Foxglove-like tools see
them."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory


class JsonDecoderFactory(DecoderFactory):
    """mcap ships no JSON decoder: this is the whole of one."""

    def decoder_for(self, message_encoding: str, schema: Schema | None):
        return json.loads if message_encoding == "json" else None


class ProtobufDecoderFactory(DecoderFactory):
    """Protobuf channels (the Foxglove scene), decoded by google.protobuf from the schema's
    FileDescriptorSet (what mcap-protobuf-support does)."""

    def decoder_for(self, message_encoding: str, schema: Schema | None):
        if message_encoding != "protobuf" or schema is None:
            return None
        from sitl_common.mcap_log import protobuf_class, protobuf_to_dict

        cls = protobuf_class(schema.name, schema.data)
        return lambda data: protobuf_to_dict(cls.FromString(data))


def _plain(value: Any) -> Any:
    """A genpy message (or field) as the dicts and lists sitl_common.mcap_log yields: nested
    messages as dicts, arrays as lists, times as {"sec", "nsec"}, non-finite floats as None."""
    if hasattr(value, "secs") and hasattr(value, "nsecs"):  # genpy Time (before: it has slots too)
        return {"sec": value.secs, "nsec": value.nsecs}
    if hasattr(value, "__slots__") and hasattr(value, "_slot_types"):
        return {name: _plain(getattr(value, name)) for name in value.__slots__}
    if isinstance(value, (bytes, bytearray)):
        return list(value)  # uint8[N] arrays come back as bytes
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def library_messages(path: Path, topics: list[str] | None = None,
                     log_time_order: bool = True) -> list[tuple[str, int, Any]]:
    """(topic, log time ns, message as plain data) of a *finished* file, through its index
    (mcap's reader), in log-time order or (`log_time_order=False`) in file order."""
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[JsonDecoderFactory(), ProtobufDecoderFactory(), Ros1DecoderFactory()])
        return [(channel.topic, message.log_time, _plain(decoded))
                for _, channel, message, decoded in reader.iter_decoded_messages(topics=topics, log_time_order=log_time_order)]


def finished_topic(path: Path, topic: str) -> list[tuple[int, Any]]:
    """(log time ns, message) of one topic of a finished file, through mcap's reader."""
    return [(t, m) for _, t, m in library_messages(path, [topic])]


# Channels stamped on arrival (docs/logs.md, docs/scripted-runs.md): they differ between two
# runs of the same flight; everything else must not, but for the FC's notices of its plant's
# silence, which are judged on the wall clock by design (fc/app.py, PLANT_SILENCE_S: a loaded
# machine may pause a lockstep plant longer than that between two steps).
ARRIVAL_STAMPED = ("/fc/mavlink/in", "/plant/commands")
WALL_CLOCK_NOTICES = ("simulator lost", "simulator back")


def deterministic_messages(path: Path) -> list[tuple[int, str, Any]]:
    """(log time, topic, message) of every message of a log but the arrival-stamped channels
    and the wall-clock notices: what two lockstep runs of the same flight must have alike (read
    by sitl_common.mcap_log)."""
    from sitl_common.mcap_log import read_messages

    return [(t, topic, m) for topic, t, m in read_messages(path) if topic not in ARRIVAL_STAMPED
            and not (topic == "/fc/log" and str(m.get("message", "")).startswith(WALL_CLOCK_NOTICES))]
