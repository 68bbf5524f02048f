"""docs/design.md's rule for this package: only ``ravencam.ibis.driver`` and its pyserial URL handler
import ``serial`` (the protocol links, the simulator and the pure modules do not)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src" / "ravencam"


def _imports_serial(path: Path) -> bool:
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "serial" for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "serial":
            return True
    return False


def test_only_the_driver_imports_serial():
    importers = sorted(str(p.relative_to(SRC)) for p in SRC.rglob("*.py") if _imports_serial(p))
    assert importers == ["ibis/driver.py", "ibis/urlhandler/protocol_ibissim.py"]


def test_the_pure_modules_load_without_serial():
    modules = (
        "ravencam.ibis.protocol, ravencam.ibis.kinematics, ravencam.ibis.sim, ravencam.ibis.telemetry_log, "
        "ravencam.ibis.recover, ravencam.ibis.state, ravencam.ibis.timing, ravencam.ibis.link_legacy"
    )
    code = f"import sys, {modules}; print('serial' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
