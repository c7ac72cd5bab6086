"""ArduPilot ArduCopter SITL with ``--model JSON``, its physics served by :mod:`.jsonsim`.

Besides ArduPilot's own ``copter.parm``, a second defaults file makes the vehicle the
airframe our physics flies: quad X (FRAME_CLASS 1, FRAME_TYPE 1; copter.parm's FRAME_TYPE 0
is plus), no battery voltage compensation (MOT_BAT_VOLT_MAX / MIN 0), hover at half thrust
(MOT_THST_HOVER 0.5, not learnt), the motor curve our physics inverts (MOT_THST_EXPO,
MOT_SPIN_MIN / MAX, MOT_PWM_MIN / MAX 1000 / 2000). Home is at 0 m altitude: at the default
584 m the air-density compensation scales every output by about 1.06. LOG_BITMASK 180223
(ArduCopter's default set plus ATTITUDE_FAST) logs ANG (attitude and its setpoint) and RATE
at the 400 Hz loop rate, so the DataFlash log itself can be checked; LOG_DISARMED 1 starts
the log at boot, so that it holds the arming event (a log opened at arming does not).
"""

from __future__ import annotations

import sys
from pathlib import Path

from mavquad.airframe import Airframe

from ..errors import StackError
from .jsonsim import PORT, SPIN_MAX, SPIN_MIN, THST_EXPO, airframe_json
from .launch import SitlMissing, StackProcess, temp_cwd

__all__ = ["ArduPilotSitl", "ardupilot_root", "AIRFRAME_DEFAULTS"]

#: Lat, lon, altitude (m), heading (deg): ArduPilot's usual test site at 0 m.
HOME = "-35.363261,149.165230,0,0"
AIRFRAME_DEFAULTS = {"FRAME_CLASS": 1, "FRAME_TYPE": 1, "MOT_BAT_VOLT_MAX": 0,
                     "MOT_BAT_VOLT_MIN": 0, "MOT_THST_HOVER": 0.5, "MOT_HOVER_LEARN": 0,
                     "MOT_THST_EXPO": THST_EXPO, "MOT_SPIN_MIN": SPIN_MIN,
                     "MOT_SPIN_MAX": SPIN_MAX, "MOT_PWM_MIN": 1000, "MOT_PWM_MAX": 2000,
                     "LOG_DISARMED": 1, "LOG_BITMASK": 180223}
BASE_PORT = 5760


def ardupilot_root(sitl: Path) -> Path:
    """``<sitl>/ardupilot`` (or ``sitl`` itself) holding ``arducopter`` and ``copter.parm``."""
    for root in (sitl / "ardupilot", sitl):
        if (root / "arducopter").is_file() and (root / "copter.parm").is_file():
            return root
    raise SitlMissing(f"no ArduPilot SITL (arducopter and copter.parm) under {sitl}")


class ArduPilotSitl:
    """ArduCopter plus our JSON physics, both in a fresh temporary cwd."""

    def __init__(self, sitl: Path, airframe: Airframe, cwd: Path | None = None) -> None:
        self.root = ardupilot_root(sitl)
        self.airframe = airframe
        self.cwd = cwd or temp_cwd("ardupilot")
        self.physics: StackProcess | None = None
        self.proc: StackProcess | None = None

    def runtime_params(self) -> dict[str, float]:
        """Set over MAVLink after boot (shown in the summary as flown): nothing beyond the
        design's export, which carries the loop settings the design assumes
        (:mod:`sitl_bridge.params.loopsettings`: ATC_RATE_FF_ENAB 0, ATC_RAT_YAW_FLTE 0)."""
        return {}

    def start(self, timeout_s: float = 60.0) -> None:
        """Start the physics, then ArduCopter; wait until its MAVLink port is up."""
        parm = self.cwd / "mavquad-airframe.parm"
        parm.write_text("".join(f"{k} {v}\n" for k, v in AIRFRAME_DEFAULTS.items()))
        self.physics = StackProcess("jsonsim", [sys.executable, "-m",
                                                "sitl_bridge.stacks.jsonsim", "--airframe-json",
                                                airframe_json(self.airframe), "--port",
                                                str(PORT)], self.cwd)
        self.physics.wait_for_output(r"jsonsim: serving", 30.0)
        self.proc = StackProcess("arducopter", [
            str(self.root / "arducopter"), "--model", "JSON:127.0.0.1", "--speedup", "1",
            "-w", "-I0", "--home", HOME, "--defaults",
            f"{self.root / 'copter.parm'},{parm}", "--serial0", "tcp:0"], self.cwd)
        up = self.proc.wait_for_output(rf"SERIAL0 on TCP port {BASE_PORT}|bind failed on port "
                                       r"\d+", timeout_s)
        if "failed" in up.group(0):  # another SITL holds the port: say so, not fly against it
            self.stop()
            raise StackError(f"arducopter: {up.group(0)} (another ArduPilot SITL is running)")

    @property
    def url(self) -> str:
        """Where to connect (TCP, the first serial port)."""
        return f"tcp:127.0.0.1:{BASE_PORT}"

    def logs(self) -> list[Path]:
        """The DataFlash logs it wrote, oldest first."""
        return sorted((self.cwd / "logs").glob("*.BIN"), key=lambda p: p.stat().st_mtime)

    def stop(self) -> None:
        """Stop ArduCopter, then the physics (idempotent)."""
        for sp in (self.proc, self.physics):
            if sp is not None:
                sp.stop()
