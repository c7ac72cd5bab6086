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
  them all (a :class:`DownloadedParams`: MAVFTP where the vehicle serves it, with defaults);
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

from .version import __version__

#: public name -> the module that defines it
_EXPORTS = {
    "Connection": "api.core", "connect": "api.core", "load_design": "api.core",
    "Flight": "api.core", "fly_design": "api.core",
    "ParamExport": "api.params", "export_params": "api.params", "load_params": "api.params",
    "save_params": "api.params", "upload_params": "api.params",
    "rollback_params": "api.params", "download_params": "api.params",
    "DownloadedParams": "params.ftp",
    "SimVehicle": "api.sim",
    "PoleCheck": "api.logs", "LogCheck": "api.logs", "check_log": "api.logs",
    "import_log": "api.logs", "CampaignTable": "api.logs", "run_campaign": "api.logs",
    "UploadReport": "params.upload", "ParamOutcome": "params.upload", "ParamFile": "params.files",
    "FlightResult": "fly", "VehicleInfo": "link.client", "ImportReport": "logs.convert",
    "BridgeError": "errors", "InputError": "errors", "LinkError": "errors",
    "LinkTimeout": "errors", "VehicleRefused": "errors", "RecordingError": "errors",
    "LogError": "errors", "ParamFileError": "errors", "CampaignError": "errors",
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
    "DownloadedParams",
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
    from .api.core import Connection, Flight, connect, fly_design, load_design
    from .api.logs import CampaignTable, LogCheck, PoleCheck, check_log, import_log, run_campaign
    from .api.params import (
        ParamExport,
        download_params,
        export_params,
        load_params,
        rollback_params,
        save_params,
        upload_params,
    )
    from .api.sim import SimVehicle
    from .errors import (
        BridgeError,
        CampaignError,
        InputError,
        LinkError,
        LinkTimeout,
        LogError,
        ParamFileError,
        RecordingError,
        VehicleRefused,
    )
    from .fly import FlightResult
    from .link.client import VehicleInfo
    from .logs.convert import ImportReport
    from .params.files import ParamFile
    from .params.ftp import DownloadedParams
    from .params.upload import ParamOutcome, UploadReport


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'sitl_bridge' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{mod}"), name)
