"""pyserial URL handlers of ravencam (pyserial imports ``protocol_<scheme>`` modules from here)."""

__all__: list[str] = []
