"""The arm telemetry log: JSONL, one object per line, host time ``t_s`` first, flushed per line.

Each line is written with a single ``write`` and flushed at once, so a ``kill -9`` of the logger loses
at most the line being written and the file stays parseable. The file is opened through
:func:`ravencam.outputs.open_output`: never through a symbolic link, and an append to a log whose last
line was torn starts on a fresh line. A failed write (a full disk) stops the log and is kept as one
sentence in :attr:`TelemetryLog.error` for the caller to report; the writer (the driver's reader thread)
never sees an exception. :func:`read_log` skips every torn line (and :func:`read_log_counted` counts them).
"""

from __future__ import annotations

import dataclasses
import json
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from ravencam.errors import InputError, OutputError
from ravencam.outputs import open_output

__all__ = ["TelemetryLog", "LogContents", "read_log", "read_log_counted", "record_of"]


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
    """Appends records to a JSONL file; thread-safe. ``path`` is created with its parent folders.

    Raises (on opening):
        OutputError: the file cannot be opened for appending (a link, a folder, no permission…), in one
            sentence that names it.
    """

    def __init__(
        self, path: str | os.PathLike, on_error: Callable[[OutputError], None] | None = None
    ) -> None:
        self.path = Path(path)
        self._file = open_output(self.path, "a", what="telemetry log", parents=True, buffering=1)
        self.torn_line_ended = self._file.torn_line_ended  # the last run's final line was cut
        self._lock = threading.Lock()
        self.lines = 0
        self.error: OutputError | None = None  # why the log stopped, if it did
        self.on_error = on_error

    def write(self, record: dict[str, Any]) -> None:
        line = json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n"
        with self._lock:
            if self._file.closed or self.error is not None:
                return
            try:
                self._file.write_line(line)
            except OutputError as err:
                self.error = err
            else:
                self.lines += 1
                return
        if self.on_error is not None:
            self.on_error(self.error)

    def close(self) -> None:
        with self._lock:
            if self._file.closed:
                return
            try:
                self._file.close()
            except OutputError as err:
                self.error = self.error or err

    def __enter__(self) -> TelemetryLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LogContents(NamedTuple):
    """What :func:`read_log_counted` read: the records, and the numbers of the torn lines it skipped."""

    records: list[dict[str, Any]]
    torn_lines: list[int]


def read_log_counted(path: str | os.PathLike) -> LogContents:
    """All records of a telemetry log, skipping (and listing) every line that is not a whole record: a
    writer killed mid-line leaves one, and an append after it starts on a fresh line.

    Raises:
        InputError: the file is missing or unreadable.
    """
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise InputError(f"cannot read the telemetry log {str(path)!r}: {err.strerror}") from err
    records, torn = [], []
    for number, line in enumerate(text.split("\n"), start=1):
        if not line:
            continue
        try:
            record = json.loads(line)
        except ValueError:
            record = None
        if not isinstance(record, dict) or "t_s" not in record:
            torn.append(number)
            continue
        records.append(record)
    return LogContents(records, torn)


def read_log(path: str | os.PathLike) -> list[dict[str, Any]]:
    """All records of a telemetry log; torn lines (a killed writer) are skipped (:func:`read_log_counted`
    says which).

    Raises:
        InputError: the file is missing or unreadable.
    """
    return read_log_counted(path).records
