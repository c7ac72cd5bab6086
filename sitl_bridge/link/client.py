"""Ground-side MAVLink helpers shared by the streamer and the uploader.

Finding the vehicle (heartbeat, flavor, parameter encoding), waiting for a reply without
losing the messages that arrive with it, and commands answered by COMMAND_ACK.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..errors import LinkTimeout, VehicleRefused
from .flavors import Flavor
from .transport import Link, mavlink

__all__ = ["VehicleInfo", "identify", "wait_for", "command", "MAV_RESULTS"]

#: The MAV_RESULT values a COMMAND_ACK may carry (anything else is a corrupted frame).
MAV_RESULTS = frozenset(v for v, e in mavlink.enums["MAV_RESULT"].items()
                         if not e.name.endswith("_ENUM_END"))


@dataclass(frozen=True)
class VehicleInfo:
    """Who answered: MAVLink ids, flavor and parameter encoding.

    Attributes
    ----------
    sysid, compid : int
        The vehicle's MAVLink system and component ids.
    flavor : {"px4", "ardupilot"}
        From the heartbeat's autopilot field.
    bytewise : bool
        PX4's parameter encoding (an integer's bytes in the float field), else a C cast.
    """

    sysid: int
    compid: int
    flavor: Flavor
    bytewise: bool


def identify(link: Link, timeout_s: float = 5.0) -> VehicleInfo:
    """Wait for a vehicle heartbeat (sending ours) and choose the parameter encoding."""
    deadline = time.monotonic() + timeout_s
    next_hb = 0.0
    while time.monotonic() < deadline:
        if time.monotonic() >= next_hb:
            link.send(link.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            # and ask for one: a lossy link need not wait out the 1 Hz heartbeats
            link.send(link.mav.command_long_encode(0, 0, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                   mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0,
                                                   0, 0, 0))
            next_hb = time.monotonic() + 0.25
        for msg, _ in link.recv(0.1):
            if msg.get_type() == "HEARTBEAT" and msg.type != mavlink.MAV_TYPE_GCS:
                ardu = msg.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
                return VehicleInfo(msg.get_srcSystem(), msg.get_srcComponent(),
                                   "ardupilot" if ardu else "px4", not ardu)
    hint = ""
    if link.endpoint.kind == "udpout":
        hint = ("; a PX4 answers only the first UDP client of a link until it restarts: "
                "listen for it with udpin:127.0.0.1:14550 instead")
    where = (f"serial device {link.endpoint.host}" if link.endpoint.kind == "serial" else
             f"{link.endpoint.kind}:{link.endpoint.host}:{link.endpoint.port}")
    raise LinkTimeout(f"no heartbeat from a vehicle on {where} within {timeout_s:g} s" + hint)


def wait_for(link: Link, pred: Callable[[Any], bool], timeout_s: float) -> Any:
    """The first message that satisfies ``pred`` within ``timeout_s`` (or None).

    Messages after it in the same read are pushed back onto the link, not lost.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        batch = link.recv(min(left, 0.05))
        for n, (msg, _addr) in enumerate(batch):
            if pred(msg):
                link.push_back(batch[n + 1 :])
                return msg


def command(link: Link, info: VehicleInfo, cmd: int, params: list[float],
            timeout_s: float = 0.25, retries: int = 20) -> Any:
    """COMMAND_LONG retried until its COMMAND_ACK; returns the ack.

    Twenty tries of 0.25 s ride out a lossy link (at 20 % loss each way a try fails with
    p = 0.36, all twenty with p = 1e-9) and give up on a dead one after 5 s; the commands
    sent here (arm, reset, message interval) may be repeated safely.

    Raises
    ------
    VehicleRefused
        The ack's result is not MAV_RESULT_ACCEPTED.
    LinkTimeout
        No ack after ``retries`` tries.
    """
    p = (params + [0.0] * 7)[:7]
    for attempt in range(retries):
        link.send(link.mav.command_long_encode(info.sysid, info.compid, cmd, attempt, *p))
        ack = wait_for(link, lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd
                       and m.get_srcSystem() == info.sysid and m.result in MAV_RESULTS
                       and m.target_system in (0, link.source_system), timeout_s)
        if ack is not None:
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise VehicleRefused(f"command {cmd} refused with result {ack.result}",
                                     command=cmd, result=int(ack.result))
            return ack
    raise LinkTimeout(f"command {cmd}: no COMMAND_ACK after {retries} tries")
