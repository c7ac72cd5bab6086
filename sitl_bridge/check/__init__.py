"""Layer 5, the pole check: a flight's closed-loop poles against its design's promise.

* :mod:`.poles`: reading an MCAP flight log and checking it (:class:`.poles.CheckResult`);
* :mod:`.report`: its table and figures;
* :mod:`.stepid`, :mod:`.cascadefit`, :mod:`.cascadecheck`: the real stacks' cascade,
  identified from step responses and checked against the design;
* :mod:`.stackloops`: each real stack's loop model, filled from its parameters.

Nothing here reads a log format other than our MCAP (that is :mod:`sitl_bridge.logs`).
"""

from __future__ import annotations

__all__: list[str] = []
