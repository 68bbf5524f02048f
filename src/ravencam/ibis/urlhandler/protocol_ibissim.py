"""``ibissim://NAME``: a simulated arm registered in this process with ``ravencam.ibis.sim.serve_url``.

pyserial looks URL handlers up as ``<package>.protocol_<scheme>.Serial``; :class:`SimSerial` is that
port: reads pull the simulator's output, writes push into it.
"""

from __future__ import annotations

import time

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from ravencam.errors import ArmConnectionError

__all__ = ["Serial", "SimSerial"]


class SimSerial(SerialBase):
    """A pyserial port on an in-process simulator: ``serial_for_url("ibissim://NAME")``."""

    def open(self) -> None:
        from ravencam.ibis.sim import lookup_url

        if self.is_open:
            raise SerialException("port is already open")
        try:
            self._arm = lookup_url(self.portstr)
        except ArmConnectionError as err:
            raise SerialException(str(err)) from err
        self._rx = bytearray()
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def _reconfigure_port(self) -> None:
        pass

    def _pull(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        try:
            self._rx += self._arm.read_available()
        except ArmConnectionError as err:
            raise SerialException(f"read failed: {err}") from err

    @property
    def in_waiting(self) -> int:
        self._pull()
        return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        while True:
            self._pull()
            if len(self._rx) >= size or (deadline is not None and time.monotonic() >= deadline):
                out, self._rx = bytes(self._rx[:size]), self._rx[size:]
                return out
            time.sleep(0.001)  # real I/O polling of the in-process link, not a wait for clock time

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        try:
            self._arm.write(bytes(data))
        except ArmConnectionError as err:
            raise SerialException(f"write failed: {err}") from err
        return len(data)

    def reset_input_buffer(self) -> None:
        self._rx = bytearray()

    def reset_output_buffer(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    cts = dsr = cd = True
    ri = False


Serial = SimSerial
