"""Run logs that standard tools open: telemetry as MCAP (JSON messages with JSON schemas, so
Foxglove reads it) and, on a CAN robot, the raw frames as a candump ``.log`` beside it.

A writer thread drains the telemetry ring (``TelemetryReader``) every 20 ms; the loop never
waits for it. Topics: ``/telemetry`` (one message per tick), ``/events`` (supervisor
transitions and faults, as they happen when the loop hands them over with ``event``),
``/summary`` (the run report, written at close).

A kill or a power cut loses little: every ``SYNC_PERIOD_S`` the chunk in progress is finished
and the file flushed and synced, so at most about a second of data is at risk; ``read_log``
reads a log without its footer record by record (every whole message before the cut).
"""

from __future__ import annotations

import json
import os
import struct
import threading
import time
from collections.abc import Callable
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
SYNC_PERIOD_S = 0.5
"""Seconds between flushing and fsync-ing the log file."""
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
        self._followed: list[tuple[str, list, Callable[[object], dict]]] = []
        self._done: list[int] = []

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

    def follow(self, event: str, items: list, to_dict: Callable[[object], dict] = dict) -> None:
        """Write each entry appended to ``items`` (e.g. the supervisor's transitions) as an
        ``event`` message within one drain period, from the writer thread."""
        self._followed.append((event, items, to_dict))
        self._done.append(0)

    def _drain(self) -> None:
        for k, (event, items, to_dict) in enumerate(self._followed):
            while self._done[k] < len(items):
                self.event(event, to_dict(items[self._done[k]]))
                self._done[k] += 1
        rows = self._reader.poll()
        n = len(rows["t"])
        for i in range(n):
            rec = _jsonable(rows, i)
            self._put("/telemetry", rec, t=rec["t"] if rec["t"] is not None else None)

    def _loop(self) -> None:
        last_sync = time.monotonic()
        while not self._stop.wait(DRAIN_PERIOD_S):
            self._drain()
            if time.monotonic() - last_sync >= SYNC_PERIOD_S:
                self._sync()
                last_sync = time.monotonic()

    def _sync(self) -> None:
        """Everything written so far on disk: the chunk in progress finished, the file synced."""
        with self._lock:
            try:
                self._writer.flush()
                os.fsync(self._file.fileno())
            except (OSError, ValueError):  # a full disk or a closed file: the run goes on
                pass

    def event(self, event: str, payload: dict) -> None:
        self._put("/events", {"event": event, **payload}, t=payload.get("t"))

    def close(self, report: dict | None = None) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._drain()
        if report is not None:
            self._put("/summary", report)
        with self._lock:
            self._writer.finish()
            self._file.close()


    def discard(self) -> None:
        """Close and remove the log and its CAN log: nothing was run (bad input)."""
        self.close()
        for p in (self.path, self.can_log_path):
            p.unlink(missing_ok=True)


def _stream_messages(f, take) -> None:
    """Every whole message of an MCAP stream in order, up to where it breaks off (a log whose
    writer was killed has no footer and may end inside a record)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    topics: dict[int, str] = {}
    records = StreamReader(f, skip_magic=False).records
    while True:
        try:
            record = next(records)
        except (StopIteration, McapError, EOFError, struct.error):
            return  # the end, or the cut: what came before it is kept
        if isinstance(record, Channel):
            topics[record.id] = record.topic
        elif isinstance(record, Message) and record.channel_id in topics:
            take(topics[record.channel_id], record.data)


class LogError(HoundInputError):
    """A run log is unreadable, truncated or not one of ours."""


def read_log(path: str | Path) -> dict:
    """Read a run log back: {"telemetry": {field: (n, w) array}, "events": [...], "summary": {...}}."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    tele: dict[str, list] = {k: [] for k in FIELDS}
    events, summary = [], None

    def take(topic: str, data: bytes) -> None:
        nonlocal summary
        d = json.loads(data)
        if not isinstance(d, dict):
            raise ValueError(f"a {topic} message is not a JSON object")
        if topic == "/telemetry":
            for k in FIELDS:
                v = d.get(k)
                tele[k].append(np.nan if v is None else v)
        elif topic == "/events":
            events.append(d)
        elif topic == "/summary":
            summary = d

    try:
        with open(path, "rb") as f:
            try:
                for _, channel, message in make_reader(f).iter_messages():
                    take(channel.topic, message.data)
            except (McapError, EOFError, struct.error):  # no footer (a killed run): record by record
                for rows in tele.values():
                    rows.clear()
                events.clear()
                summary = None
                f.seek(0)
                _stream_messages(f, take)
    except FileNotFoundError:
        raise LogError(f"{path}: no such log") from None
    except (McapError, ValueError, KeyError, EOFError, OSError, struct.error) as e:
        raise LogError(f"{path}: not a readable hound run log ({type(e).__name__}: {e})") from None
    if summary is None and not tele["t"]:
        raise LogError(f"{path}: MCAP file without hound telemetry (foreign or empty)")

    def arr(k: str) -> np.ndarray:
        rows = [[np.nan if e is None else e for e in (x if isinstance(x, list) else [x])] for x in tele[k]]
        return np.array(rows, dtype=float).reshape(len(rows), FIELDS[k])

    return {"telemetry": {k: arr(k) for k in FIELDS}, "events": events, "summary": summary}
