"""The arm telemetry log: JSONL, one object per line, host time ``t_s`` first, flushed per line.

Each line is written with a single ``write`` and flushed at once, so a ``kill -9`` of the logger loses
at most the line being written and the file stays parseable: :func:`read_log` skips a truncated last
line and rejects damage anywhere else.
"""

from __future__ import annotations

import dataclasses
import json
import os
import threading
from pathlib import Path
from typing import Any

from ravencam.errors import InputError

__all__ = ["TelemetryLog", "read_log", "record_of"]


def record_of(t_s: float, message: Any) -> dict[str, Any]:
    """A log record of a protocol message (a dataclass) or a plain dict, ``t_s`` and ``kind`` first."""
    if dataclasses.is_dataclass(message):
        body = dataclasses.asdict(message)
        kind = type(message).__name__.lower()
    else:
        body = dict(message)
        kind = body.pop("kind", "event")
    return {"t_s": round(t_s, 6), "kind": kind, **body}


class TelemetryLog:
    """Appends records to a JSONL file; thread-safe. ``path`` is created with its parent folders."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "a", encoding="utf-8", buffering=1)
        except OSError as err:
            raise InputError(f"cannot write the telemetry log {str(self.path)!r}: {err.strerror}") from err
        self._lock = threading.Lock()
        self.lines = 0

    def write(self, record: dict[str, Any]) -> None:
        line = json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n"
        with self._lock:
            if self._file.closed:
                return
            self._file.write(line)
            self._file.flush()
            self.lines += 1

    def close(self) -> None:
        with self._lock:
            self._file.close()

    def __enter__(self) -> "TelemetryLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_log(path: str | os.PathLike) -> list[dict[str, Any]]:
    """All records of a telemetry log; a truncated last line (a killed writer) is skipped.

    Raises:
        InputError: the file is missing, or a line other than the last is not a JSON object with ``t_s``.
    """
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise InputError(f"cannot read the telemetry log {str(path)!r}: {err.strerror}") from err
    lines = text.split("\n")
    records = []
    for number, line in enumerate(lines, start=1):
        if not line:
            continue
        try:
            record = json.loads(line)
            if not isinstance(record, dict) or "t_s" not in record:
                raise ValueError("not an object with t_s")
        except ValueError as err:
            if number == len(lines):  # the last line, without its newline: cut by a kill
                break
            raise InputError(f"{path}:{number}: not a telemetry record ({err})") from err
        records.append(record)
    return records
