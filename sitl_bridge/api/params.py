"""The public API of the bridge for parameters: export, read, write, upload, roll back,
download (what ``sitl-bridge params`` does).

A thin facade over :mod:`sitl_bridge.params.gains`, :mod:`sitl_bridge.params.files` and
:mod:`sitl_bridge.params.upload`; re-exported by :mod:`sitl_bridge`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import InputError
from .core import DEFAULT_RETRIES, DEFAULT_TIMEOUT_S, Connection, Progress, _design, _opened

if TYPE_CHECKING:
    from mavquad.design import LoadedDesign

    from ..link.flavors import Flavor
    from ..params.files import ParamFile
    from ..params.ftp import DownloadedParams
    from ..params.gains import RangeIssue
    from ..params.upload import UploadReport

__all__ = ["ParamExport", "export_params", "load_params", "save_params", "upload_params",
           "rollback_params", "download_params"]


@dataclass(frozen=True)
class ParamExport:
    """A design's gains as one stack's parameters (:func:`export_params`).

    Attributes
    ----------
    params : ParamFile
        ``values`` (name -> value in the stack's units), ``types``, header comments.
    issues : list of RangeIssue
        Values outside the stack's documented ranges (the stacks accept them).
    flavor : str
        "px4" or "ardupilot".
    """

    params: ParamFile
    issues: list[RangeIssue]
    flavor: str

    @property
    def values(self) -> dict[str, float]:
        """Parameter name -> value (the stack's units: rad/s gains, s time constants)."""
        return dict(self.params.values)


def export_params(design: LoadedDesign | str | Path, flavor: Flavor = "px4") -> ParamExport:
    """Translate a design's gains into PX4 or ArduPilot rate and angle parameters.

    Parameters
    ----------
    design : LoadedDesign or str or pathlib.Path
        The design, or its ``design.json``.
    flavor : {"px4", "ardupilot"}
        The stack.

    Returns
    -------
    ParamExport
        The parameters and any out-of-range values (``sitl-bridge params export --strict``
        refuses those).
    """
    from ..params.gains import export_paramfile
    from ..version import __version__

    if flavor not in ("px4", "ardupilot"):
        raise InputError(f"flavor {flavor!r}: choose 'px4' or 'ardupilot'")
    pf, issues = export_paramfile(_design(design), flavor, __version__)
    return ParamExport(pf, list(issues), flavor)


def load_params(path: str | Path) -> ParamFile:
    """Read a QGroundControl ``.params`` or a MAVProxy/Mission Planner ``.parm`` file.

    Parameters
    ----------
    path : str or pathlib.Path
        The file; its format is chosen by the extension.

    Returns
    -------
    ParamFile
        ``values`` (name -> value), ``types`` (MAV_PARAM_TYPE), header comments.

    Raises
    ------
    ParamFileError
        Unreadable, a bad line, a duplicate name (the message names the line).
    """
    from ..params.files import read_params

    return read_params(path)


def save_params(params: ParamFile | ParamExport, path: str | Path) -> Path:
    """Write parameters as ``.params`` (QGroundControl) or ``.parm`` (by the extension).

    Parameters
    ----------
    params : ParamFile or ParamExport
        What to write.
    path : str or pathlib.Path
        The file.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from ..params.files import format_of, write_params

    format_of(path)
    write_params(path, params.params if isinstance(params, ParamExport) else params)
    return Path(path)


def upload_params(vehicle: Connection | str, params: ParamFile | ParamExport | str | Path, *,
           design: LoadedDesign | str | Path | None = None, force: bool = False,
           allow_out_of_range: bool = False, rollback_path: str | Path | None = None,
           timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES,
           heartbeat_timeout_s: float = 5.0, progress: Progress | None = None
           ) -> UploadReport:
    """Set parameters on a vehicle with the guard, verification and rollback of
    ``sitl-bridge params upload``.

    Nothing is sent before the rollback copy is saved and every check passed (finite values,
    documented ranges unless ``allow_out_of_range``, names on the vehicle's list, a design
    whose certificate passed and gains in its certified box unless ``force``). Each value is
    set and re-read; on any failure the old values are restored.

    Parameters
    ----------
    vehicle : Connection or str
        An open connection, or a connection string opened and closed here.
    params : ParamFile or ParamExport or str or pathlib.Path
        The values, or a ``.params`` / ``.parm`` file.
    design : LoadedDesign or str or pathlib.Path, optional
        The design the values fly; without it (or outside its box, or with a failed
        certificate) only ``force`` uploads.
    force : bool
        Upload without a design, outside its certified box, or for a design whose
        certificate failed.
    allow_out_of_range : bool
        Upload values outside the stack's documented ranges.
    rollback_path : str or pathlib.Path, optional
        Where the old values are saved first; default beside a ``params`` file
        (``NAME.rollback.params``). Required when ``params`` is not a file: give one path per
        vehicle.
    timeout_s : float
        Wait per request, s (shortened to a few round trips on a fast link).
    retries : int
        Tries per request; the link is declared dead after ``timeout_s * retries`` s.
    heartbeat_timeout_s : float
        Wait for the vehicle's heartbeat, s.
    progress : callable, optional
        Called with one line of text per step (each parameter set, restored...).

    Returns
    -------
    UploadReport
        ``ok``, ``message``, ``failure_kind`` ("refused", "link", "mismatch" or ""),
        ``rollback_path`` and per parameter ``outcomes`` (``name``, ``old``, ``new``,
        ``final``, ``state``); ``table()`` formats them.

    Raises
    ------
    LinkTimeout
        No heartbeat, or the link died before anything was sent.
    ParamFileError, InputError
        An unreadable parameter file or design.
    """
    from ..params.upload import rollback_path_for
    from ..params.upload import upload as _upload

    if isinstance(params, (str, Path)):
        path = Path(params)
        pf = load_params(path)
        rb = Path(rollback_path) if rollback_path is not None else rollback_path_for(path)
    else:
        if rollback_path is None:
            raise InputError("upload: give rollback_path (where the old values are saved "
                             "first) when the parameters are not a file")
        pf = params.params if isinstance(params, ParamExport) else params
        rb = Path(rollback_path)
    d = None if design is None else _design(design)
    with _opened(vehicle) as conn:
        return _upload(conn.link, pf, design=d, force=force,
                       allow_out_of_range=allow_out_of_range, timeout_s=timeout_s,
                       retries=retries, rollback_path=rb,
                       heartbeat_timeout_s=heartbeat_timeout_s, progress=progress)


def rollback_params(vehicle: Connection | str, report: UploadReport, *,
             timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES,
             progress: Progress | None = None) -> UploadReport:
    """Put back the values a successful :func:`upload_params` replaced (its rollback copy).

    Use it when one vehicle of several refused and the others must not keep the new values.

    Parameters
    ----------
    vehicle : Connection or str
        The vehicle that ``report`` came from.
    report : UploadReport
        What :func:`upload_params` returned for it (its ``rollback_path`` holds the old values).
    timeout_s, retries : float, int
        As :func:`upload_params`.
    progress : callable, optional
        One line per step.

    Returns
    -------
    UploadReport
        Of the restoring upload (forced: the old values need no certificate).

    Raises
    ------
    InputError
        ``report`` has no rollback copy (the upload refused before saving one: nothing was
        sent, so nothing needs restoring).
    """
    if report.rollback_path is None or not Path(report.rollback_path).exists():
        raise InputError("rollback: that upload saved no rollback copy (nothing was sent)")
    rb = Path(report.rollback_path)
    return upload_params(vehicle, rb, force=True, allow_out_of_range=True,
                  rollback_path=rb.with_name(f"{rb.stem}.undo{rb.suffix}"),
                  timeout_s=timeout_s, retries=retries, progress=progress)


def download_params(vehicle: Connection | str, *, method: str = "auto",
                    with_defaults: bool = True, timeout_s: float = DEFAULT_TIMEOUT_S,
                    retries: int = DEFAULT_RETRIES, heartbeat_timeout_s: float = 5.0,
                    progress: Callable[[int, int], None] | None = None) -> DownloadedParams:
    """Read every parameter of a vehicle (``sitl-bridge params download``).

    Through MAVLink FTP where the vehicle serves ``@PARAM/param.pck`` (ArduPilot 4.1 and
    later: one packed file, 2-4 times faster), else with PARAM_REQUEST_LIST; both give the
    same names, types and values (the parameters guide, "Download").

    Parameters
    ----------
    vehicle : Connection or str
        An open connection, or a connection string.
    method : {"auto", "ftp", "list"}
        "auto": MAVFTP on an ArduPilot, PARAM_REQUEST_LIST when it refuses, stays silent or
        sends a file that does not decode, and on PX4; "ftp": MAVFTP or an error; "list":
        PARAM_REQUEST_LIST only.
    with_defaults : bool
        Ask MAVFTP for the firmware's defaults too (``defaults`` of the result).
    timeout_s : float
        Wait per request, s.
    retries : int
        Tries per request.
    heartbeat_timeout_s : float
        Wait for the vehicle's heartbeat, s.
    progress : callable, optional
        Called with (parameters received, parameters the vehicle has); through MAVFTP
        estimated from the bytes received until the file is whole.

    Returns
    -------
    DownloadedParams
        A :class:`~sitl_bridge.params.files.ParamFile` (every value, its MAV_PARAM_TYPE, the
        vehicle's ids and header comments saying where and how it came; :func:`save_params`
        writes it) with ``method`` ("ftp" or "list"), ``fallback`` (why MAVFTP was not used)
        and ``defaults`` (name -> default; None without MAVFTP).

    Raises
    ------
    InputError
        An unknown ``method``.
    LinkTimeout
        No heartbeat, or parameters that never came.
    VehicleRefused
        ``method="ftp"`` and the vehicle does not serve the file.
    """
    from ..link.client import identify
    from ..params.upload import METHODS, download_all, quiet_if_slow
    from ..version import __version__

    if method not in METHODS:
        raise InputError(f"method {method!r}: choose one of {', '.join(METHODS)}")
    with _opened(vehicle) as conn:
        with quiet_if_slow(conn.link, timeout_s, retries):  # a radio: streams quieted
            info = identify(conn.link, heartbeat_timeout_s)
            pf = download_all(conn.link, info, timeout_s, retries, progress, method=method,
                              with_defaults=with_defaults)
    how = "MAVFTP @PARAM/param.pck" if pf.method == "ftp" else "PARAM_REQUEST_LIST"
    if pf.fallback:
        how += f" (MAVFTP not used: {pf.fallback})"
    pf.comments = [f"downloaded by sitl-bridge {__version__} from {info.flavor} vehicle "
                   f"sysid {info.sysid} compid {info.compid}", f"method: {how}"]
    if pf.defaults is not None:
        differ = sum(1 for n, v in pf.values.items() if pf.defaults.get(n, v) != v)
        pf.comments.append(f"defaults: {differ} of {len(pf.values)} parameters differ from "
                           "their defaults")
    return pf
