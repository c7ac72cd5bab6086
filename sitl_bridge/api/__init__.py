"""Layer 9, the Python API's implementation; the public names are ``sitl_bridge.__all__``.

* :mod:`.core`: links, designs and flights; :mod:`.params`: parameters;
* :mod:`.sim`: our simulated vehicle as a context manager; :mod:`.logs`: logs and campaigns.
"""

from __future__ import annotations

__all__: list[str] = []
