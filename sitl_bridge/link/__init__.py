"""Layer 1, MAVLink links: transports (UDP, TCP), the lean codec, the client, relays.

* :mod:`.transport`: connection strings, the dialect chosen once, signing, :class:`.transport.Link`;
* :mod:`.lean`: a small MAVLink 2 codec for the hot loop;
* :mod:`.client`: a vehicle's identity, commands and their acknowledgements;
* :mod:`.relay`: a fault relay (loss, delay, reordering) between two endpoints;
* :mod:`.fuzz`: hostile frames for a vehicle under test;
* :mod:`.protocol`: protocol constants shared by both ends (stack flavours, GCS messages).

Nothing here knows parameters, designs or flights.
"""

from __future__ import annotations

__all__: list[str] = []
