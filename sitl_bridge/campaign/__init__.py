"""Layer 8, robustness campaigns: many flights over an uncertainty set, on Dask.

* :mod:`.vary`: the uncertainty set (``--vary``) and the airframe of each point;
* :mod:`.plan`: the campaign's configuration and its planned flights;
* :mod:`.rows`: one flight's result row (CSV and JSON);
* :mod:`.cold`: a flight in fresh processes;
* :mod:`.warm`: a worker that keeps its vehicle and streamer across flights;
* :mod:`.post`: the child that records and checks a warm flight;
* :mod:`.run`: the whole campaign; :mod:`.report`: its table and figures.
"""

from __future__ import annotations

__all__: list[str] = []
