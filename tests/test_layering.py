"""mavquad never imports sitl_bridge, pymavlink or mcap (the design core stays pure)."""

from __future__ import annotations

import ast
from pathlib import Path

FORBIDDEN = ("sitl_bridge", "pymavlink", "mcap")
CORE = Path(__file__).resolve().parents[1] / "mavquad"


def test_core_imports_nothing_of_the_bridge() -> None:
    offenders = []
    for path in sorted(CORE.glob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            for n in names:
                if n.split(".")[0] in FORBIDDEN:
                    offenders.append(f"{path.name}: {n}")
    assert not offenders, offenders
