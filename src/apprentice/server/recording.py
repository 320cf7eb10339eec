"""What the robot did, kept for playback: decisions, executed motions, joint states.

The served job adds an entry for every action on a decision (taken or refused),
every executed step (with the motion plan it ran, when it moved an arm) and the
joint angles of the cell's devices after it. The page's Playback tab scrubs
through them (``GET /api/playback``); ``GET /api/playback.mcap`` writes them as an
MCAP file (JSON messages with JSON schemas, one topic per kind: Foxglove opens it),
and ``serve --record FILE`` writes that file when the server stops.
"""

from __future__ import annotations

import collections
import datetime as _dt
import io
import json
import threading
import time
from typing import IO, Any

__all__ = ["KINDS", "Recording", "read_mcap"]

#: topic per kind of entry
KINDS = {
    "decision": "/apprentice/decisions",
    "motion": "/apprentice/motions",
    "joint_state": "/apprentice/joint_states",
}
_SCHEMAS: dict[str, dict[str, Any]] = {
    "decision": {
        "type": "object",
        "title": "apprentice.Decision",
        "properties": {
            "seq": {"type": "integer"},
            "time": {"type": "string"},
            "user": {"type": "string"},
            "verb": {"type": "string"},
            "decision": {"type": "integer"},
            "version": {"type": "integer"},
            "result": {"type": "string"},
        },
    },
    "motion": {
        "type": "object",
        "title": "apprentice.Motion",
        "properties": {
            "seq": {"type": "integer"},
            "step": {"type": "integer"},
            "primitive": {"type": "string"},
            "device": {"type": "string"},
            "success": {"type": "boolean"},
            "joint_names": {"type": "array", "items": {"type": "string"}},
            "times": {"type": "array", "items": {"type": "number"}},
            "joint_trajectory": {"type": "array"},
        },
    },
    "joint_state": {
        "type": "object",
        "title": "apprentice.JointState",
        "properties": {
            "seq": {"type": "integer"},
            "step": {"type": "integer"},
            "devices": {"type": "object"},
        },
    },
}


class Recording:
    """The job's playback entries, in order (the newest ``keep``); thread-safe."""

    def __init__(self, keep: int = 20_000) -> None:
        self.entries: collections.deque[dict[str, Any]] = collections.deque(maxlen=keep)
        self.seq = 0
        self.limits: dict[str, dict[str, Any]] = {}  # device -> joints, lower, upper
        self._lock = threading.Lock()

    def add(self, kind: str, data: dict[str, Any]) -> dict[str, Any]:
        if kind not in KINDS:
            raise ValueError(f"unknown playback entry kind {kind!r}")
        with self._lock:
            self.seq += 1
            entry = {
                **data,
                "seq": self.seq,
                "kind": kind,
                "time": data.get("time")
                or _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds"),
                "log_time_ns": time.time_ns(),
            }
            self.entries.append(entry)
            return entry

    def to_json(self, after: int = 0, limit: int = 5000) -> dict[str, Any]:
        with self._lock:
            items = [e for e in self.entries if e["seq"] > after][:limit]
            return {"entries": items, "total": self.seq, "limits": dict(self.limits)}

    def write_mcap(self, stream: IO[bytes]) -> int:
        """Write every entry kept as MCAP; the number of messages written."""
        from mcap.writer import Writer

        with self._lock:
            entries = list(self.entries)
            limits = dict(self.limits)
        writer = Writer(stream)
        writer.start(profile="", library="apprentice")
        channels: dict[str, int] = {}
        for kind, topic in KINDS.items():
            schema = writer.register_schema(
                name=_SCHEMAS[kind]["title"],
                encoding="jsonschema",
                data=json.dumps(_SCHEMAS[kind]).encode(),
            )
            channels[kind] = writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema
            )
        for entry in entries:
            stamp = int(entry["log_time_ns"])
            writer.add_message(
                channel_id=channels[entry["kind"]],
                log_time=stamp,
                publish_time=stamp,
                sequence=int(entry["seq"]),
                data=json.dumps(entry, separators=(",", ":"), default=str).encode(),
            )
        writer.add_metadata(
            "apprentice.joint_limits", {k: json.dumps(v) for k, v in limits.items()}
        )
        writer.finish()  # type: ignore[no-untyped-call]
        return len(entries)

    def mcap_bytes(self) -> bytes:
        out = io.BytesIO()
        self.write_mcap(out)
        return out.getvalue()


def read_mcap(stream: IO[bytes]) -> list[tuple[str, dict[str, Any]]]:
    """(topic, message) of every message in an MCAP file written by :class:`Recording`."""
    from mcap.reader import make_reader

    reader = make_reader(stream)
    return [
        (channel.topic, json.loads(message.data))
        for _, channel, message in reader.iter_messages(log_time_order=True)
    ]
