"""Who holds a serial port: the process behind an exclusive lock, from ``/proc`` (Linux). No pyserial.

pyserial's ``exclusive=True`` takes a ``flock`` on the device; ``/proc/locks`` names the process that
holds it. Where that says nothing (another kernel, a lock taken without ``flock``), the processes with the
device open are found through ``/proc/*/fd``.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["port_holders", "describe_holders"]


def _cmdline(pid: int) -> str:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return ""
    return " ".join(p.decode(errors="replace") for p in raw.split(b"\0") if p)


def port_holders(port: str, locks: bool = True) -> list[tuple[int, str]]:
    """``(pid, command line)`` of the processes that lock (else, or with ``locks=False`` only, have open)
    the device ``port``; empty for a URL, a missing device, or where ``/proc`` says nothing this user may
    read."""
    try:
        st = os.stat(os.path.realpath(port))
    except OSError:
        return []
    device = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    pids: list[int] = []
    try:
        for line in Path("/proc/locks").read_text().splitlines() if locks else ():
            fields = line.split()
            # "1: FLOCK  ADVISORY  WRITE 18565 00:1b:3 0 EOF"
            if len(fields) >= 6 and fields[1] == "FLOCK" and fields[5] == device and fields[4].isdigit():
                pids.append(int(fields[4]))
    except OSError:
        pass
    if not pids:
        for proc in Path("/proc").glob("[0-9]*"):
            if int(proc.name) == os.getpid():
                continue
            try:
                if any(_same(fd, st) for fd in (proc / "fd").iterdir()):
                    pids.append(int(proc.name))
            except OSError:
                continue
    return [(pid, _cmdline(pid)) for pid in dict.fromkeys(pids)]


def _same(fd: Path, st: os.stat_result) -> bool:
    try:
        return os.path.samestat(os.stat(fd), st)
    except OSError:
        return False


def describe_holders(holders: list[tuple[int, str]]) -> str:
    """``pid 123 (python -m ravencam arm log …)`` for each holder, the calling process named as such."""
    parts = []
    for pid, cmd in holders[:3]:
        what = "this process" if pid == os.getpid() else (cmd[:120] or "command line unknown")
        parts.append(f"pid {pid} ({what})")
    return "; ".join(parts)
