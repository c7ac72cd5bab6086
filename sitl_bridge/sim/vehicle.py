"""The simulated vehicle: its parts (body, telemetry, parameters, commands, offboard input)
on one or more links, and the loops that drive them (real time, or lockstep).

Lockstep: physics advances one control period (1 / ``SIM_CTRL_HZ``) per received
``SET_ACTUATOR_CONTROL_TARGET`` (offboard) or ``SYSTEM_TIME`` (a tick from an onboard-mode
peer); telemetry that falls due in simulated time is sent after each advance, so a peer that
answers every ATTITUDE drives the simulation as fast as the two processes exchange packets.
With one link, each turn is one blocking ``recvfrom`` (with the kernel's timeout) and one
``sendto``. The watchdog counts simulated time, so it cannot trip in lockstep. With
``lockstep_timeout_s`` set, a lockstep vehicle that hears no tick for that long (wall time)
while flying offboard advances one control period holding the last setpoint: what a lost
setpoint or a lost ATTITUDE does to a real loop, in simulated time (and the watchdog can
then trip). Without it, a lost packet stalls a lockstep flight.
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable, Sequence
from typing import Any

from ..link.protocol import data_stream_intervals, ftp_nak, ping_reply, timesync_reply
from ..link.transport import Address, Link, mavlink
from ..params.definitions import store_for
from .body import Body
from .commands import Commands
from .config import DEFAULT_INTERVALS_S, Stats, VehicleConfig
from .offboard import OffboardInput
from .param_server import ParamServer
from .physics import State
from .telemetry import Telemetry

__all__ = ["Vehicle"]


class Vehicle:
    """The simulated vehicle on its links. Drive it with :meth:`run` (or ``handle`` and
    ``body.advance``)."""

    def __init__(self, cfg: VehicleConfig, links: Link | Sequence[Link],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.links = [links] if isinstance(links, Link) else list(links)
        self.link = self.links[0]
        self.clock = clock
        self.params = store_for(cfg.flavor, cfg.strict_params)
        self.stats = Stats()
        self.body = Body(cfg, self.params, self.stats, self.statustext)
        self.telemetry = Telemetry(cfg, self.params, self.body, self.links, self._error_counts)
        self.param_server = ParamServer(cfg, self.params, self.stats, self.links,
                                        self.statustext)
        self.offboard = OffboardInput(self.body, self.stats, self.link.source_system)
        self.commands = Commands(cfg, self.body, self.telemetry, self.offboard, self.stats,
                                 self.links, self.statustext)
        self.running = True

    # -- what the CLI and the tests read ------------------------------------------------
    @property
    def state(self) -> State:
        """The body's state (quaternion, body rates rad/s, torque N m)."""
        return self.body.state

    @property
    def t_s(self) -> float:
        """Simulated time, s."""
        return self.body.t_s

    @property
    def bad_frames(self) -> int:
        """Frames that failed to parse, over all links."""
        return sum(link.bad_frames for link in self.links)

    @property
    def signing_refused(self) -> int:
        """Frames refused by signing (unsigned, bad signature, replayed), over all links."""
        return sum(link.signing_stats.refused for link in self.links)

    def _error_counts(self) -> tuple[int, int, int, int]:
        """SYS_STATUS errors_count1-4: bad frames, refused setpoints, refused by signing,
        handler errors."""
        return (self.bad_frames, self.stats.bad_setpoints, self.signing_refused,
                self.stats.handler_errors)

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Announce ``text`` (<= 50 chars) to every peer on every link."""
        msg = self.link.mav.statustext_encode(severity, text[:50].encode())
        for link in self.links:
            link.send(msg)

    # -- dispatch ---------------------------------------------------------------------
    def handle(self, msg: Any, addr: Address, link: Link | None = None) -> bool:
        """Process one received message; True when it is a lockstep tick."""
        link = link or self.link
        t = msg.get_type()
        if t == "SET_ACTUATOR_CONTROL_TARGET":
            taken = self.offboard.handle(msg)
            if taken and not self.cfg.lockstep and self.body.armed:
                self.body.control()  # real time: a fresh setpoint takes effect at once
            return taken
        if t == "SYSTEM_TIME":
            return True
        mine = getattr(msg, "target_system", 0) in (0, self.link.source_system)
        if t in ("COMMAND_LONG", "COMMAND_INT") and mine:
            self.commands.handle(msg, addr, link)
        elif t == "PARAM_REQUEST_LIST" and mine:
            self.param_server.handle_list(link, addr)
        elif t == "PARAM_REQUEST_READ" and mine:
            self.param_server.handle_read(msg, addr, link)
        elif t == "PARAM_SET" and mine:
            self.param_server.handle_set(msg, addr, link)
        elif t == "PING" and msg.target_system == 0:
            link.send(ping_reply(link.mav, msg), addr)
        elif t == "TIMESYNC":
            reply = timesync_reply(link.mav, msg, int(self.body.t_s * 1e9))
            if reply is not None:
                link.send(reply, addr)
        elif t == "FILE_TRANSFER_PROTOCOL" and mine:
            link.send(ftp_nak(link.mav, msg), addr)
        elif t == "REQUEST_DATA_STREAM" and mine:
            li = self.links.index(link)
            for name, interval in data_stream_intervals(msg, tuple(DEFAULT_INTERVALS_S)).items():
                self.telemetry.set_interval(
                    li, addr, name, self.commands.clamp_interval(interval) if interval else 0.0)
        return False

    def handle_safely(self, msg: Any, addr: Address, link: Link) -> bool:
        """:meth:`handle`, counting (not raising) an error in handling one message."""
        try:
            return self.handle(msg, addr, link)
        except Exception:  # noqa: BLE001 - hostile input must not stop the vehicle
            self.stats.handler_errors += 1
            return False

    def _poll(self, timeout_s: float) -> list[tuple[Any, Address, Link]]:
        """Messages from every link: those queued, or the first to arrive within the timeout.

        One link (the lockstep case): one blocking receive of one datagram.
        """
        if len(self.links) == 1:
            lk = self.link
            return [(m, a, lk) for m, a in lk.recv(timeout_s, max_datagrams=1)]
        out = [(m, a, lk) for lk in self.links for m, a in lk.recv(0.0)]
        if not out and timeout_s > 0:
            ready, _, _ = select.select(self.links, [], [], timeout_s)
            out = [(m, a, lk) for lk in ready for m, a in lk.recv(0.0)]
        return out

    def _emit_batched(self) -> None:
        for lk in self.links:
            lk.begin_batch()
        self.telemetry.emit_due()
        for lk in self.links:
            lk.flush()

    # -- loops ------------------------------------------------------------------------
    def run(self, stop: Callable[[], bool] = lambda: False) -> None:
        """Serve until ``stop()`` is true (checked at least every 0.1 s)."""
        if self.cfg.lockstep:
            self.telemetry.silence("HEARTBEAT")  # sent on the wall clock instead
            self._run_lockstep(stop)
        else:
            self._run_realtime(stop)

    def _run_realtime(self, stop: Callable[[], bool]) -> None:
        body = self.body
        dt = 1.0 / self.cfg.physics_hz
        start = self.clock()
        while self.running and not stop():
            now = self.clock()
            target = now - start
            if body.t_s + dt <= target:
                behind = target - body.t_s
                if behind > 0.5:  # the process was stalled: skip ahead, do not spiral
                    body.t_s = target - dt
                while body.t_s + dt <= target:
                    body.advance(dt)
                self._emit_batched()
            wait = max(0.0, start + body.t_s + dt - self.clock())
            for msg, addr, link in self._poll(0.0 if self.param_server.queue
                                              else min(wait, 0.1)):
                self.handle_safely(msg, addr, link)
            self.param_server.drain()

    def _run_lockstep(self, stop: Callable[[], bool]) -> None:
        body = self.body
        next_hb = self.clock()
        timeout_s = self.cfg.lockstep_timeout_s
        last_tick = self.clock()
        period_s = body.control_period_s
        while self.running and not stop():
            if self.clock() >= next_hb:  # heartbeats keep the wall clock, not the sim's
                self.telemetry.send_message("HEARTBEAT")
                next_hb = self.clock() + 1.0
            ticks = 0
            wait = (0.0 if self.param_server.queue else
                    (min(0.1, timeout_s) if timeout_s else 0.1))
            for msg, addr, link in self._poll(wait):
                if self.handle_safely(msg, addr, link):
                    ticks += 1
                elif msg.get_type() == "PARAM_SET":
                    period_s = body.control_period_s  # SIM_CTRL_HZ may have changed
            if ticks:
                last_tick = self.clock()
            elif timeout_s and body.armed and self.clock() - last_tick >= timeout_s:
                last_tick = self.clock()
                if body.last_setpoint_s is None:  # the first ATTITUDE was lost: offer again
                    self.telemetry.send_message("ATTITUDE")
                else:  # a lost packet: the loop holds its last setpoint for a period
                    ticks = 1
                    self.stats.held_periods += 1
            for _ in range(ticks):
                body.advance(period_s)
                self._emit_batched()
            if self.param_server.queue:
                self.param_server.drain()

    def summary(self) -> str:
        """One line for the end of a run."""
        s = self.stats
        return (f"sitl-bridge sim: {self.body.t_s:.2f} s simulated, {s.steps} physics steps, "
                f"{s.setpoints} setpoints ({s.bad_setpoints} refused), {s.commands} commands, "
                f"{s.params_set} parameters set ({s.params_refused} refused), "
                f"{s.failsafes} failsafes, {self.bad_frames} bad frames, "
                f"{s.stale_setpoints} duplicate or reordered setpoints, "
                f"{self.signing_refused} frames refused by signing, "
                f"{s.handler_errors} handler errors")
