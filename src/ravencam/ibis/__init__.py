"""The IBIS camera arm: protocols, kinematics, driver and simulator (see docs/arm.md).

Submodules are imported on their own (``ravencam.ibis.driver`` pulls in pyserial):
:mod:`~ravencam.ibis.protocol`, :mod:`~ravencam.ibis.legacy`, :mod:`~ravencam.ibis.kinematics`,
:mod:`~ravencam.ibis.recover`, :mod:`~ravencam.ibis.timing`, :mod:`~ravencam.ibis.state`,
:mod:`~ravencam.ibis.driver` with its links :mod:`~ravencam.ibis.link_framed` and
:mod:`~ravencam.ibis.link_legacy`, :mod:`~ravencam.ibis.ports`, :mod:`~ravencam.ibis.commands`,
:mod:`~ravencam.ibis.sim`, :mod:`~ravencam.ibis.clock`, :mod:`~ravencam.ibis.telemetry_log`.
"""

__all__: list[str] = []
