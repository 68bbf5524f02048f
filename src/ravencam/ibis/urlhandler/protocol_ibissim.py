"""``ibissim://NAME``: a simulated arm registered in this process with ``ravencam.ibis.sim.serve_url``."""

from ravencam.ibis.driver import SimSerial as Serial

__all__ = ["Serial"]
