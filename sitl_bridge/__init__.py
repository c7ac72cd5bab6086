"""sitl_bridge: carries a mavquad design into MAVLink flight stacks (parameters, SITL, logs).

This package owns every byte that crosses a process boundary.

The public API (everything in ``__all__``; modules not listed here are internal and may
change):

* links: :func:`connect` opens a vehicle link from a connection string (a
  :class:`Connection`, a context manager; signing optional);
* parameters: :func:`export_params` turns a design into a stack's parameters,
  :func:`load_params` / :func:`save_params` read and write ``.params`` / ``.parm``,
  :func:`upload_params` sets them with the guard, verification and rollback of
  ``sitl-bridge params upload`` (an :class:`UploadReport` per parameter),
  :func:`rollback_params` puts back what an upload replaced, :func:`download_params` reads
  them all;
* flights: :class:`SimVehicle` runs our simulated vehicle in a subprocess (a context manager
  that stops it), :func:`fly_design` flies a design against a vehicle (a :class:`Flight`);
* logs: :func:`import_log` converts a ULog, DataFlash or tlog to MCAP, :func:`check_log`
  checks a log's poles against its design (a :class:`LogCheck` with ``to_json()`` and
  ``plot(path)``);
* campaigns: :func:`run_campaign` flies many flights over an uncertainty set (a
  :class:`CampaignTable`).

Errors are the exceptions the CLI prints as one line: :class:`BridgeError` and its
subclasses. Names are imported on first use, so ``import sitl_bridge`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: public name -> the module that defines it
_EXPORTS = {
    "Connection": "api", "connect": "api", "load_design": "api", "Flight": "api",
    "fly_design": "api",
    "ParamExport": "api_params", "export_params": "api_params", "load_params": "api_params",
    "save_params": "api_params", "upload_params": "api_params",
    "rollback_params": "api_params", "download_params": "api_params",
    "SimVehicle": "api_sim",
    "PoleCheck": "api_logs", "LogCheck": "api_logs", "check_log": "api_logs",
    "import_log": "api_logs", "CampaignTable": "api_logs", "run_campaign": "api_logs",
    "UploadReport": "upload", "ParamOutcome": "upload", "ParamFile": "paramfile",
    "FlightResult": "fly", "VehicleInfo": "client", "ImportReport": "logs.convert",
    "BridgeError": "errors", "InputError": "errors", "LinkError": "errors",
    "LinkTimeout": "errors", "VehicleRefused": "errors", "RecordingError": "errors",
    "LogError": "logcheck", "ParamFileError": "paramfile", "CampaignError": "campaign",
}

__all__ = [
    "__version__",
    "Connection",
    "connect",
    "load_design",
    "ParamExport",
    "export_params",
    "load_params",
    "save_params",
    "upload_params",
    "rollback_params",
    "download_params",
    "Flight",
    "fly_design",
    "SimVehicle",
    "PoleCheck",
    "LogCheck",
    "check_log",
    "import_log",
    "CampaignTable",
    "run_campaign",
    "UploadReport",
    "ParamOutcome",
    "ParamFile",
    "FlightResult",
    "VehicleInfo",
    "ImportReport",
    "BridgeError",
    "InputError",
    "LinkError",
    "LinkTimeout",
    "VehicleRefused",
    "RecordingError",
    "LogError",
    "ParamFileError",
    "CampaignError",
]

if TYPE_CHECKING:
    from .api import Connection, Flight, connect, fly_design, load_design
    from .api_logs import CampaignTable, LogCheck, PoleCheck, check_log, import_log, run_campaign
    from .api_params import (
        ParamExport,
        download_params,
        export_params,
        load_params,
        rollback_params,
        save_params,
        upload_params,
    )
    from .api_sim import SimVehicle
    from .campaign import CampaignError
    from .client import VehicleInfo
    from .errors import (
        BridgeError,
        InputError,
        LinkError,
        LinkTimeout,
        RecordingError,
        VehicleRefused,
    )
    from .fly import FlightResult
    from .logcheck import LogError
    from .logs.convert import ImportReport
    from .paramfile import ParamFile, ParamFileError
    from .upload import ParamOutcome, UploadReport


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'sitl_bridge' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{mod}"), name)
