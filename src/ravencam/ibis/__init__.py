"""The IBIS camera arm: protocols, kinematics, driver and simulator (see docs/arm.md).

Submodules are imported on their own (``ravencam.ibis.driver`` pulls in pyserial):
:mod:`~ravencam.ibis.protocol`, :mod:`~ravencam.ibis.legacy`, :mod:`~ravencam.ibis.kinematics`,
:mod:`~ravencam.ibis.driver`, :mod:`~ravencam.ibis.sim`, :mod:`~ravencam.ibis.clock`,
:mod:`~ravencam.ibis.telemetry_log`.
"""

__all__: list[str] = []
