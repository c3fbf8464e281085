"""Run logs that standard tools open: telemetry as MCAP (JSON messages with JSON schemas, so
Foxglove reads it) and, on a CAN robot, the raw frames as a candump ``.log`` beside it.

A writer thread drains the telemetry ring (``TelemetryReader``) every 0.1 s; the loop never
waits for it. Topics: ``/telemetry`` (one message per tick), ``/events`` (supervisor
transitions and faults), ``/summary`` (the run report, written at close).
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
from mcap.writer import Writer

from hound_deploy.errors import HoundInputError
from hound_deploy.telemetry import FIELDS, TelemetryRing

SCHEMA_VERSION = 1

TELEMETRY_SCHEMA = {
    "type": "object", "title": "hound.Telemetry",
    "properties": {k: ({"type": "number"} if w == 1 else {"type": "array", "items": {"type": "number"},
                                                          "minItems": w, "maxItems": w})
                   for k, w in FIELDS.items()},
}
EVENT_SCHEMA = {"type": "object", "title": "hound.Event",
                "properties": {"event": {"type": "string"}, "tick": {"type": "integer"}, "t": {"type": "number"},
                               "reason": {"type": "string"}, "src": {"type": "string"}, "dst": {"type": "string"},
                               "kind": {"type": "string"}, "motors": {"type": "array", "items": {"type": "string"}},
                               "detail": {"type": "string"}}}
"""A log event: ``event`` is "transition" or "fault"; a fault's record adds ``kind``, ``motors``,
``detail`` (``hound_deploy.faults.Fault``). Logs written before faults were records have no
``event``: their ``kind`` was the event's (``event_type`` reads both)."""
SUMMARY_SCHEMA = {"type": "object", "title": "hound.RunReport"}


def event_type(e: dict) -> str | None:
    """A logged event's type ("transition", "fault"), in logs of either layout (``EVENT_SCHEMA``)."""
    return e.get("event", e.get("kind"))


DRAIN_PERIOD_S = 0.02
"""The writer takes the ring's new rows this often: two rows (~0.5 ms of JSON) per wake-up, so
it never holds the interpreter long while the loop waits for it."""


def _jsonable(row: dict[str, np.ndarray], i: int) -> dict:
    out = {}
    for k, v in row.items():
        x = v[i]
        vals = [None if not np.isfinite(e) else float(e) for e in x]
        out[k] = vals[0] if len(vals) == 1 else vals
    return out


def can_log_path(path: str | Path) -> Path:
    """The candump .log beside the MCAP log ``path`` (``run.mcap`` → ``run.can.log``)."""
    return Path(path).with_suffix(".can.log")


class RunLog:
    """``start()`` the writer thread, ``event(...)`` for transitions/faults, ``close(report)``."""

    def __init__(self, path: str | Path, ring: TelemetryRing) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="", library=f"hound-toolkit runlog v{SCHEMA_VERSION}")
        ids = {}
        for topic, name, schema in (("/telemetry", "hound.Telemetry", TELEMETRY_SCHEMA),
                                    ("/events", "hound.Event", EVENT_SCHEMA),
                                    ("/summary", "hound.RunReport", SUMMARY_SCHEMA)):
            sid = self._writer.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            ids[topic] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self._channels = ids
        self._reader = ring.reader()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True, name="runlog")
        self.messages = 0

    @property
    def can_log_path(self) -> Path:
        """Where the raw CAN frames go (candump format), beside the MCAP file."""
        return can_log_path(self.path)

    def start(self) -> "RunLog":
        self._thread.start()
        return self

    def _put(self, topic: str, payload: dict, t: float | None = None) -> None:
        ns = int((time.time() if t is None else t) * 1e9)
        with self._lock:
            self._writer.add_message(self._channels[topic], log_time=ns, publish_time=ns,
                                     data=json.dumps(payload).encode(), sequence=self.messages)
            self.messages += 1

    def _drain(self) -> None:
        rows = self._reader.poll()
        n = len(rows["t"])
        for i in range(n):
            rec = _jsonable(rows, i)
            self._put("/telemetry", rec, t=rec["t"] if rec["t"] is not None else None)

    def _loop(self) -> None:
        while not self._stop.wait(DRAIN_PERIOD_S):
            self._drain()

    def event(self, event: str, payload: dict) -> None:
        self._put("/events", {"event": event, **payload}, t=payload.get("t"))

    def close(self, report: dict | None = None) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._drain()
        if report is not None:
            self._put("/summary", report)
        with self._lock:
            self._writer.finish()
            self._file.close()


class LogError(HoundInputError):
    """A run log is unreadable, truncated or not one of ours."""


def read_log(path: str | Path) -> dict:
    """Read a run log back: {"telemetry": {field: (n, w) array}, "events": [...], "summary": {...}}."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    tele: dict[str, list] = {k: [] for k in FIELDS}
    events, summary = [], None
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages():
                d = json.loads(message.data)
                if channel.topic == "/telemetry":
                    for k in FIELDS:
                        v = d.get(k)
                        tele[k].append(np.nan if v is None else v)
                elif channel.topic == "/events":
                    events.append(d)
                elif channel.topic == "/summary":
                    summary = d
    except FileNotFoundError:
        raise LogError(f"{path}: no such log") from None
    except (McapError, ValueError, KeyError, EOFError, OSError) as e:
        raise LogError(f"{path}: not a readable hound run log ({type(e).__name__}: {e})") from None
    if summary is None and not tele["t"]:
        raise LogError(f"{path}: MCAP file without hound telemetry (foreign or empty)")

    def arr(k: str) -> np.ndarray:
        rows = [[np.nan if e is None else e for e in (x if isinstance(x, list) else [x])] for x in tele[k]]
        return np.array(rows, dtype=float).reshape(len(rows), FIELDS[k])

    return {"telemetry": {k: arr(k) for k in FIELDS}, "events": events, "summary": summary}
