"""Quieting a vehicle's telemetry streams while the ground side does parameter work.

A 57,600-baud telemetry radio carries about 5.7 kB/s, and a vehicle's streams may fill it:
our simulated vehicle sends ATTITUDE and ATTITUDE_QUATERNION at 250 Hz (about 21 kB/s), so a
radio drops most of what it is given, PARAM_VALUE replies included. :func:`quiet_streams`
listens for a moment, asks the vehicle to stop each message it streams that parameter work
does not read (``MAV_CMD_SET_MESSAGE_INTERVAL`` with -1), and afterwards puts each back:
to the interval the vehicle reported for it (``MAV_CMD_GET_MESSAGE_INTERVAL``, answered by
``MESSAGE_INTERVAL``), or to its default (interval 0) where it did not say.

Both PX4 and ArduPilot apply intervals per link (the serial port the commands came in on),
so a ground station sharing that radio is quieted too, and restored with it.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from ..errors import LinkTimeout, VehicleRefused
from .client import VehicleInfo, command, wait_for
from .transport import Link, mavlink

__all__ = ["quiet_streams", "QuietReport", "KEEP"]

#: Messages never quieted: the vehicle's liveness and what parameter work and commands read.
KEEP = frozenset({"HEARTBEAT", "PARAM_VALUE", "COMMAND_ACK", "STATUSTEXT", "MESSAGE_INTERVAL",
                  "FILE_TRANSFER_PROTOCOL", "TIMESYNC", "PING", "BAD_DATA", "UNKNOWN"})
#: How long the streams are listened to, s.
LISTEN_S = 1.0


@dataclass
class QuietReport:
    """What was quieted: message name -> the interval it is put back to, us (0: default)."""

    restore_us: dict[str, float] = field(default_factory=dict)
    #: messages the vehicle would not quiet (it refused, or did not answer)
    kept: list[str] = field(default_factory=list)


def _streamed(link: Link, info: VehicleInfo | None, listen_s: float
              ) -> tuple[VehicleInfo | None, list[str]]:
    """The vehicle (``info``, else the source that sends the most, from the frames' headers:
    no heartbeat needs to get through a flooded link first) and the names of the messages it
    streams, most frequent first."""
    seen: Counter[tuple[int, int, str]] = Counter()
    deadline = time.monotonic() + listen_s
    next_hb = 0.0
    while time.monotonic() < deadline:
        if time.monotonic() >= next_hb:  # a vehicle streams to a ground station it has heard
            link.send(link.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            next_hb = time.monotonic() + 0.5
        for msg, _addr in link.recv(0.05):
            kind = msg.get_type()
            if kind in KEEP or msg.get_srcSystem() == link.source_system:
                continue
            seen[(msg.get_srcSystem(), msg.get_srcComponent(), kind)] += 1
    if info is None:
        sources: Counter[tuple[int, int]] = Counter()
        for (sysid, compid, _kind), n in seen.items():
            sources[(sysid, compid)] += n
        if not sources:
            return None, []
        (sysid, compid), _n = sources.most_common(1)[0]
        # the flavor is not known yet: only the ids matter for commands
        info = VehicleInfo(sysid, compid, "px4", True)
    names = [k for (sy, co, k), _n in seen.most_common() if (sy, co) == (info.sysid,
                                                                         info.compid)]
    return info, names


def _current_interval_us(link: Link, info: VehicleInfo, msg_id: int, timeout_s: float
                         ) -> float | None:
    """The interval the vehicle reports for ``msg_id`` (None: it does not say)."""
    try:
        command(link, info, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, [float(msg_id)],
                timeout_s, 3)
    except (VehicleRefused, LinkTimeout):
        return None
    got = wait_for(link, lambda m: m.get_type() == "MESSAGE_INTERVAL"
                   and m.message_id == msg_id, timeout_s * 4)
    return None if got is None or got.interval_us <= 0 else float(got.interval_us)


@contextmanager
def quiet_streams(link: Link, info: VehicleInfo | None = None, *, timeout_s: float = 0.25,
                  retries: int = 20, listen_s: float = LISTEN_S,
                  say: Callable[[str], None] = lambda _m: None) -> Iterator[QuietReport]:
    """Quiet the vehicle's streams inside the ``with`` block, and restore them after it.

    Parameters
    ----------
    link, info
        The link and the vehicle (:func:`~sitl_bridge.link.client.identify`); without
        ``info``, the vehicle is the source that sends the most (its heartbeat may not get
        through the flood yet: quiet first, then identify).
    timeout_s, retries
        Per command: the wait for its ack and the tries (a slow link needs them).
    listen_s
        How long to listen for what the vehicle streams, s.
    say
        Progress, one line per step.

    Yields
    ------
    QuietReport
        The messages quieted and what each is put back to.
    """
    report = QuietReport()
    target, names = _streamed(link, info, listen_s)
    for name in names:
        assert target is not None
        msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
        if msg_id is None:
            continue
        before = _current_interval_us(link, target, msg_id, timeout_s)
        try:
            command(link, target, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [float(msg_id), -1.0],
                    timeout_s, retries)
        except (VehicleRefused, LinkTimeout):
            report.kept.append(name)
            continue
        report.restore_us[name] = 0.0 if before is None else before
    if report.restore_us:
        say(f"quieted {len(report.restore_us)} streams for the parameter work: "
            f"{', '.join(report.restore_us)}"
            + (f" (kept: {', '.join(report.kept)})" if report.kept else ""))
    try:
        yield report
    finally:
        failed = []
        for name, interval_us in report.restore_us.items():
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            assert target is not None
            try:
                command(link, target, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                        [float(msg_id), interval_us], timeout_s, retries)
            except (VehicleRefused, LinkTimeout):
                failed.append(name)
        if report.restore_us:
            say(f"restored {len(report.restore_us) - len(failed)} streams"
                + (f"; could not restore {', '.join(failed)} (the vehicle restores them at "
                   "its next boot)" if failed else ""))
