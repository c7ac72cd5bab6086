"""Check every flight log in a folder and print a table of verdicts."""

import sys
from pathlib import Path

import sitl_bridge

folder = Path(sys.argv[1] if len(sys.argv) > 1 else "logs")
print(f"{'log':<24}{'verdict':<14}{'worst pole error':>17}  first reason")
for path in sorted(p for p in folder.iterdir() if p.suffix in (".mcap", ".ulg", ".bin")):
    check = sitl_bridge.check_log(path)
    errors = [p.error_rad_s for p in check.poles if p.error_rad_s is not None]
    worst = f"{max(errors):.3f} rad/s" if errors else "-"
    reason = check.reasons[0][:50] if check.reasons else ""
    print(f"{path.name:<24}{check.verdict:<14}{worst:>17}  {reason}".rstrip())
