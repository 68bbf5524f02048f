"""The view's address: ``[HOST:]PORT`` parsed, and whether it is reachable from other machines."""

from __future__ import annotations

import ipaddress
import re
import secrets

from ravencam.errors import ConfigError

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "is_loopback", "new_token", "parse_address"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
_ADDRESS = re.compile(r"\d+|[^-].*:.*")  # a port, or anything with a colon (HOST:PORT, checked later)


def parse_address(text: str | None) -> tuple[str, int]:
    """``"8765"``, ``"0.0.0.0:8765"``, ``"[::1]:8765"`` or ``""`` (the default) → ``(host, port)``.

    Port 0 asks the system for a free port (the URL printed at start names the one it got).
    """
    text = (text or "").strip()
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = DEFAULT_HOST, text
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError as err:
        raise ConfigError(
            f"--view {text!r}: the port {port_text!r} is not a number (expected [HOST:]PORT)"
        ) from err
    if not 0 <= port <= 65535:
        raise ConfigError(f"--view {text!r}: port {port} is outside 0…65535")
    return host, port


def is_loopback(host: str) -> bool:
    """True for addresses only this machine reaches (127.0.0.0/8, ::1, ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name other than localhost may resolve anywhere
        return False


def new_token() -> str:
    """A fresh control token (URL-safe, 128 bits)."""
    return secrets.token_urlsafe(16)


def with_default_view(args: list[str], option: str = "--view") -> list[str]:
    """Command-line ``args`` with the default address after a bare ``--view`` (one followed by nothing,
    by another option, or by a word that is neither a port nor ``HOST:PORT``, such as a run log), so
    ``demo --view`` and ``replay --view run.jsonl`` work."""
    out: list[str] = []
    for k, arg in enumerate(args):
        out.append(arg)
        if arg == "--":
            return out + list(args[k + 1 :])
        if arg == option:
            nxt = args[k + 1] if k + 1 < len(args) else None
            if nxt is None or not _ADDRESS.fullmatch(nxt):
                out.append(f"{DEFAULT_HOST}:{DEFAULT_PORT}")
    return out
