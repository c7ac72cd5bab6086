"""The ``sitl-bridge`` command (thin: parsing and printing only)."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sitl-bridge``; the bridge is not built yet."""
    args = sys.argv[1:] if argv is None else argv
    what = args[0] if args else "(no command)"
    print(f"sitl-bridge: {what}: not built yet (see the issue tracker)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
