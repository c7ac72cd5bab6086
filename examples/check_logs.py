"""Check every flight log in a folder and print a table of verdicts.

Our MCAP records carry their design; a real stack's log (.ulg, .bin) is checked against the
design given as the second argument (the one uploaded before that flight).
"""

import sys
from pathlib import Path

import sitl_bridge

folder = Path(sys.argv[1] if len(sys.argv) > 1 else "logs")
uploaded = Path(sys.argv[2]) if len(sys.argv) > 2 else None
print(f"{'log':<28}{'verdict':<14}{'worst pole error':>17}  first reason")
for path in sorted(p for p in folder.iterdir() if p.suffix in (".mcap", ".ulg", ".bin")):
    design = uploaded if path.suffix != ".mcap" else None
    check = sitl_bridge.check_log(path, design=design)
    errors = [p.error_rad_s for p in check.poles if p.error_rad_s is not None]
    worst = f"{max(errors):.3f} rad/s" if errors else "-"
    reason = check.reasons[0][:50] if check.reasons else ""
    print(f"{path.name:<28}{check.verdict:<14}{worst:>17}  {reason}".rstrip())
