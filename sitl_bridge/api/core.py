"""The public API of the bridge: links and flights (what ``sitl-bridge fly`` does).

A thin, stable facade over the modules that do the work (:mod:`sitl_bridge.link.transport`,
:mod:`sitl_bridge.params.upload`, :mod:`sitl_bridge.fly`); the CLI is parsing and printing on top
of it. Errors are the exceptions of :mod:`sitl_bridge.errors` (the CLI prints them as one
line): :class:`~sitl_bridge.errors.InputError` for a file or setting that is unusable,
:class:`~sitl_bridge.errors.LinkError` for a connection string or socket,
:class:`~sitl_bridge.errors.LinkTimeout` when the vehicle does not answer,
:class:`~sitl_bridge.errors.VehicleRefused` when it refuses.

Parameters are in :mod:`sitl_bridge.api.params`, logs and campaigns in
:mod:`sitl_bridge.api.logs`, the simulated vehicle in :mod:`sitl_bridge.api.sim`; everything
public is re-exported by :mod:`sitl_bridge`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

from ..errors import InputError, RecordingError

if TYPE_CHECKING:
    from mavquad.design import LoadedDesign

    from ..fly import FlightResult, Mode
    from ..link.client import VehicleInfo
    from ..link.transport import Link

__all__ = ["Connection", "connect", "load_design", "Flight", "fly_design",
           "DEFAULT_TIMEOUT_S", "DEFAULT_RETRIES"]

#: Per parameter request: the wait for an answer, s, and the tries (as ``sitl-bridge``).
DEFAULT_TIMEOUT_S = 0.25
DEFAULT_RETRIES = 20

Progress = Callable[[str], None]


class Connection:
    """An open MAVLink 2 link to one vehicle; a context manager that closes it.

    Made by :func:`connect`.

    Parameters
    ----------
    url : str
        The connection string it was opened from.
    link : Link
        The underlying :class:`sitl_bridge.link.transport.Link` (counters: ``datagrams_rx``,
        ``bad_frames``, ``signing_stats``).
    """

    def __init__(self, url: str, link: Link) -> None:
        self.url = url
        self.link = link

    def identify(self, heartbeat_timeout_s: float = 5.0) -> VehicleInfo:
        """Wait for the vehicle's heartbeat and say who it is.

        Parameters
        ----------
        heartbeat_timeout_s : float
            How long to wait for a heartbeat, s.

        Returns
        -------
        VehicleInfo
            ``sysid``, ``compid``, ``flavor`` ("px4" or "ardupilot"), parameter encoding.

        Raises
        ------
        LinkTimeout
            No heartbeat within ``heartbeat_timeout_s``.
        """
        from ..link.client import identify

        return identify(self.link, heartbeat_timeout_s)

    def counters(self) -> str:
        """What the link received, refused or could not read (one line)."""
        lk = self.link
        sg = lk.signing_stats
        text = (f"link: {lk.datagrams_rx} datagrams received, {lk.bad_frames} bad frames, "
                f"{lk.foreign_frames} from other addresses")
        if lk.signing_key is not None:
            text += (f", refused by signing: {sg.unsigned} unsigned, {sg.bad_signature} bad "
                     f"signature, {sg.replayed} replayed")
        return text

    def close(self) -> None:
        """Close the socket (again is harmless)."""
        self.link.close()

    def __enter__(self) -> Connection:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Connection({self.url!r})"


def connect(url: str, *, signing_key: bytes | str | Path | None = None,
            baud: int | None = None, rtscts: bool = False) -> Connection:
    """Open a link to a vehicle from a connection string, as ``--connect`` does.

    Parameters
    ----------
    url : str
        ``udpout:HOST:PORT`` (send to a vehicle listening there), ``udpin:HOST:PORT``
        (listen for one), ``tcp:HOST:PORT``, or a serial device: ``/dev/ttyACM0`` (a flight
        controller on USB), ``/dev/ttyUSB0,57600`` (pymavlink's spelling) or
        ``serial:/dev/ttyUSB0:57600``.
    signing_key : bytes or str or pathlib.Path, optional
        MAVLink 2 signing: the 32-byte key itself, or a file holding it or a passphrase
        (SHA-256, as MAVProxy). Everything sent is signed, only frames signed with it are
        accepted.
    baud : int, optional
        A serial device's rate when the URL gives none (default: 115200 for
        ``/dev/ttyACM*``, 57600 otherwise, as ground stations open radios).
    rtscts : bool
        RTS/CTS hardware flow control on a serial device.

    Returns
    -------
    Connection
        Use it in a ``with`` block, or call ``close()``.

    Raises
    ------
    LinkError
        A malformed URL, an address in use, a host that does not resolve, an unreadable key;
        a serial device that is absent, busy or not permitted (named in the message).
    """
    from ..link.transport import load_signing_key, open_link

    key = signing_key
    if isinstance(key, (str, Path)):
        key = load_signing_key(str(key))
    if key is not None and len(key) != 32:
        raise InputError(f"signing key: {len(key)} bytes, a MAVLink 2 key is 32")
    return Connection(url, open_link(url, signing_key=key, baud=baud, rtscts=rtscts))


@contextmanager
def _opened(vehicle: Connection | str) -> Iterator[Connection]:
    """``vehicle`` itself, or a connection to that URL closed at the end."""
    if isinstance(vehicle, Connection):
        yield vehicle
        return
    with connect(vehicle) as conn:
        yield conn


def load_design(path: str | Path) -> LoadedDesign:
    """Read a ``design.json`` (what ``--design`` reads).

    Parameters
    ----------
    path : str or pathlib.Path
        The design document (schema ``mavquad.design/2``).

    Returns
    -------
    LoadedDesign
        Gains, box, poles (rad/s), the document itself in ``doc``.

    Raises
    ------
    InputError
        The file cannot be read, is not JSON, or is not a valid design (the message says which).
    """
    from mavquad.api import load_design as read_design
    from mavquad.errors import MavquadError

    try:  # mavquad reads and checks it; the bridge's callers catch its own error type
        return read_design(path)
    except MavquadError as exc:
        raise InputError(str(exc)) from None


def _design(design: LoadedDesign | str | Path) -> LoadedDesign:
    return load_design(design) if isinstance(design, (str, Path)) else design


@dataclass(frozen=True)
class Flight:
    """One flight flown by :func:`fly_design`.

    Attributes
    ----------
    result : FlightResult
        Received trajectory (``t_s`` in s, ``x`` = phi rad, p rad/s, theta rad, q rad/s,
        psi rad, r rad/s), counters, ``stopped_by``.
    record : pathlib.Path or None
        The MCAP flight record, if one was asked for.
    recorded_messages : int
        Messages in it.
    """

    result: FlightResult
    record: Path | None = None
    recorded_messages: int = 0

    def summary(self) -> str:
        """One paragraph for the terminal (as ``sitl-bridge fly`` prints)."""
        return self.result.summary()


def fly_design(design: LoadedDesign | str | Path, vehicle: Connection | str, *,
        mode: Mode = "offboard", duration_s: float = 10.0,
        init_rad: tuple[float, float, float] = (0.3, -0.2, 0.1), rate_hz: float = 250.0,
        record: str | Path | None = None, flush_interval_s: float = 1.0,
        upload_params: bool = True, excitation: float | None = None,
        resets: tuple[tuple[float, float, float], ...] | None = None,
        heartbeat_timeout_s: float = 5.0, telemetry_timeout_s: float = 1.0,
        progress: Progress | None = None, metadata: dict[str, str] | None = None,
        on_recorded: Callable[[Path, int], None] | None = None) -> Flight:
    """Fly a design against a vehicle (``sitl-bridge fly``), optionally recording it.

    Parameters
    ----------
    design : LoadedDesign or str or pathlib.Path
        The design, or its ``design.json``.
    vehicle : Connection or str
        An open connection, or a connection string (e.g. ``SimVehicle.url``).
    mode : {"offboard", "onboard"}
        Offboard: we stream torque setpoints; onboard: the vehicle's own controller flies
        the uploaded gains.
    duration_s : float
        Simulated seconds.
    init_rad : tuple of float
        Initial roll, pitch, yaw, rad.
    rate_hz : float
        Control rate, Hz.
    record : str or pathlib.Path, optional
        Record the flight to this MCAP file (for :func:`sitl_bridge.check_log`).
    flush_interval_s : float
        Longest time between recorded chunks reaching the disk, s.
    upload_params : bool
        Onboard: upload the design's gains first.
    excitation : float, optional
        Offboard: PRBS excitation as a fraction of the maximum torque (default 0.5 % when
        recording, else none).
    resets : tuple, optional
        Further initial conditions (rad) at equal shares of the flight (default three when
        recording, else none).
    heartbeat_timeout_s, telemetry_timeout_s : float
        Wait for a heartbeat, s; stop when ATTITUDE is stale this long, s.
    progress : callable, optional
        One line of text per step.
    metadata : dict, optional
        Extra ``mavquad.flight`` metadata in the record.
    on_recorded : callable, optional
        Called with (record path, messages) once the record is closed, also when the flight
        failed (the file then ends where the flight did).

    Returns
    -------
    Flight
        The result and the record.

    Raises
    ------
    LinkTimeout, VehicleRefused, RecordingError
        No heartbeat or stale telemetry; a refused command; the record could not be written.
    """
    from ..fly import fly as _fly

    d = _design(design)
    recorder = None
    with _opened(vehicle) as conn:
        try:
            if record is not None:
                from ..record.child import RecorderClient

                recorder = RecorderClient(str(record), design_doc=d.doc, metadata={
                    "mode": mode, "rate_hz": str(rate_hz), "duration_s": str(duration_s),
                    "init_rad": ",".join(f"{v:g}" for v in init_rad), "connect": conn.url,
                    "flush_interval_s": str(flush_interval_s), **(metadata or {})},
                    flush_interval_s=flush_interval_s)
            res = _fly(d, conn.link, mode=mode, duration_s=duration_s, init=init_rad,
                       rate_hz=rate_hz, heartbeat_timeout_s=heartbeat_timeout_s,
                       progress=progress, recorder=recorder, upload_params=upload_params,
                       telemetry_timeout_s=telemetry_timeout_s, excitation=excitation,
                       resets=resets)
        except RecordingError:
            recorder = None  # it has stopped; the error says where the file ends
            raise
        finally:
            count = 0
            if recorder is not None:
                recorder.close()
                count = recorder.count
                if on_recorded is not None:
                    on_recorded(Path(str(record)), count)
    return Flight(res, None if record is None else Path(record), count)
