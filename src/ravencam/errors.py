"""The one exception tree of ravencam.

Every error a user can hit is a :class:`RavencamError`. Each subclass also inherits the builtin that
matches it, so ``except ValueError`` or ``except TimeoutError`` keeps working for callers that do not
know ravencam. Foreign exceptions are translated at the edge with ``raise ... from err``; messages name
the value, the allowed range and the file or field.
"""

from __future__ import annotations

__all__ = [
    "RavencamError",
    "ConfigError",
    "CalibrationError",
    "InputError",
    "GeometryError",
    "DegenerateBasisError",
    "ArmError",
    "ArmConnectionError",
    "ArmTimeoutError",
    "ArmProtocolError",
    "ArmStateError",
    "ArmValueError",
    "ArmBusyError",
    "ArmLinkError",
    "PerceptionError",
    "DatasetError",
    "CheckpointError",
    "SceneError",
    "SourceError",
    "OutputError",
    "RavencamWarning",
    "ConfigWarning",
]


class RavencamError(Exception):
    """Base of every error raised by ravencam."""


class ConfigError(RavencamError, ValueError):
    """A configuration value, file or key is invalid."""


class CalibrationError(ConfigError):
    """A camera calibration file is missing, malformed or inconsistent."""


class InputError(RavencamError, ValueError):
    """A user-supplied data file (detections, pose, images, logs) is invalid."""


class GeometryError(RavencamError, ValueError):
    """A geometric quantity cannot be computed from the given inputs."""


class DegenerateBasisError(GeometryError):
    """The camera basis is undefined (optical axis near vertical and no horizontal vector given)."""


class ArmError(RavencamError):
    """Base of errors of the camera arm (IBIS) link."""


class ArmConnectionError(ArmError, ConnectionError):
    """The arm's serial port cannot be opened, or the link went down."""


class ArmTimeoutError(ArmError, TimeoutError):
    """The arm did not answer in time (no banner, no telemetry, no acknowledgement)."""


class ArmProtocolError(ArmError, ValueError):
    """The device on the port does not speak an IBIS protocol, or sent something unusable."""


class ArmStateError(ArmError, RuntimeError):
    """A command was refused because the arm's state is unknown, stale or inconsistent."""


class ArmValueError(ArmError, ValueError):
    """An argument for the arm is invalid (an unknown move letter, steps out of range): not the wire."""


class ArmBusyError(ArmConnectionError):
    """The arm's serial port is held by another process."""


class ArmLinkError(ArmError, FileExistsError):
    """A simulator's link path is taken: a file that is not a link, or another live simulator's link."""


class PerceptionError(RavencamError):
    """Base of errors of the perception layer."""


class DatasetError(PerceptionError, ValueError):
    """An annotation file or image of a dataset is invalid."""


class CheckpointError(PerceptionError, ValueError):
    """A model checkpoint is missing, of the wrong kind, or incompatible."""


class SceneError(RavencamError, ValueError):
    """A synthetic scene cannot be built or written as asked."""


class SourceError(RavencamError, OSError):
    """A camera source cannot be opened or delivered a frame of the wrong kind."""


class OutputError(RavencamError, OSError):
    """An output file cannot be written: it exists, is a link, its folder is missing, the disk is full…

    ``errno`` is that of the underlying :class:`OSError` when there is one.
    """


class RavencamWarning(RavencamError, UserWarning):
    """Base of the warnings of ravencam; the CLI prints each as one ``warning: …`` line.

    Also a :class:`RavencamError`: where warnings are turned into errors (``simplefilter("error")``),
    ``except RavencamError`` catches them too.
    """


class ConfigWarning(RavencamWarning):
    """A setting is suspicious but not wrong (an unknown ``RAVENCAM_*`` variable, which is ignored)."""
