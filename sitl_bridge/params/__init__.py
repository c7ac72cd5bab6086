"""Layer 2, parameters: each stack's definitions, K <-> gains, files, the guard, upload.

* :mod:`.definitions`: the parameters each stack serves (names, types, defaults, ranges);
* :mod:`.loopsettings`: the loop settings a design assumes (filters, loop rate, FF);
* :mod:`.gains`: a design's K as a stack's cascade gains and back;
* :mod:`.files`: ``.params`` / ``.parm`` files;
* :mod:`.guard`: what an upload may change on an armed or flying vehicle;
* :mod:`.upload`: set, verify and roll back; download.
"""

from __future__ import annotations

__all__: list[str] = []
