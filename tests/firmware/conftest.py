"""Fixtures for the firmware tests: one build of the firmware, runner and host tool per session."""

from __future__ import annotations

import shutil

import pytest
from support.simavr import FirmwareBuild, build_firmware, build_host_tool, requirements_missing


@pytest.fixture(scope="session")
def host_tool() -> str:
    """The host build of the firmware's plain C++ units (g++), see firmware/host/ibis_host.cpp."""
    if not shutil.which("g++") or not shutil.which("make"):
        pytest.skip("needs g++ and make (Debian packages g++, make)")
    return str(build_host_tool())


@pytest.fixture(scope="session")
def firmware() -> FirmwareBuild:
    """The AVR firmware ELF and the simavr runner; skips only where a Debian package is missing."""
    missing = requirements_missing()
    if missing:
        pytest.skip(missing)
    return build_firmware()
