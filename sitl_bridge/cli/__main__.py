"""``python -m sitl_bridge.cli``: the ``sitl-bridge`` command."""

from __future__ import annotations

import sys

from . import main

sys.exit(main())
