"""Helpers shared by tests (real parts: builds, simulators, ptys); importable as ``support``."""
