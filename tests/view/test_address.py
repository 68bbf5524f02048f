"""``--view [HOST:]PORT``: parsing, the default after a bare ``--view``, what counts as loopback."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ravencam.errors import ConfigError
from ravencam.view.address import is_loopback, parse_address, with_default_view


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("", ("127.0.0.1", 8765)),
        (None, ("127.0.0.1", 8765)),
        ("9000", ("127.0.0.1", 9000)),
        ("0.0.0.0:8765", ("0.0.0.0", 8765)),
        ("[::1]:80", ("::1", 80)),
        ("localhost:0", ("localhost", 0)),
        (":8080", ("127.0.0.1", 8080)),
    ],
)
def test_parse_address(text, want):
    assert parse_address(text) == want


def test_bad_addresses_name_the_value_and_the_form():
    with pytest.raises(
        ConfigError, match=r"--view 'host:http': the port 'http' is not a number \(expected \[HOST:\]PORT\)"
    ):
        parse_address("host:http")
    with pytest.raises(ConfigError, match=r"--view '70000': port 70000 is outside 0…65535"):
        parse_address("70000")


@given(st.integers(0, 65535), st.sampled_from(["127.0.0.1", "0.0.0.0", "[::1]", "localhost", "10.1.2.3"]))
def test_an_address_is_kept_after_view(port, host):
    text = f"{host}:{port}"
    assert with_default_view(["demo", "--view", text]) == ["demo", "--view", text]
    assert parse_address(text) == (host.strip("[]"), port)


@pytest.mark.parametrize(
    ("args", "want"),
    [
        (["demo", "--view"], ["demo", "--view", "127.0.0.1:8765"]),
        (["demo", "--view", "--steps", "10"], ["demo", "--view", "127.0.0.1:8765", "--steps", "10"]),
        (["replay", "--view", "run.jsonl"], ["replay", "--view", "127.0.0.1:8765", "run.jsonl"]),
        (["demo", "--view", "9000"], ["demo", "--view", "9000"]),
        (
            ["demo", "--view", "host:http"],
            ["demo", "--view", "host:http"],
        ),  # meant as an address: parse_address says why not
        (["demo", "--view=9000"], ["demo", "--view=9000"]),
        (["demo", "--", "--view"], ["demo", "--", "--view"]),
    ],
)
def test_a_bare_view_gets_the_default(args, want):
    assert with_default_view(args) == want


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("127.8.0.1", True),
        ("::1", True),
        ("localhost", True),
        ("0.0.0.0", False),
        ("::", False),
        ("192.168.1.4", False),
        ("example.org", False),
    ],
)
def test_loopback(host, loopback):
    assert is_loopback(host) is loopback


def test_parsing_the_option_loads_no_web_framework():
    import subprocess
    import sys

    code = (
        "import sys; from ravencam.view.address import parse_address, with_default_view; "
        "print(','.join(m for m in ('aiohttp', 'cv2', 'numpy', 'torch') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == ""
