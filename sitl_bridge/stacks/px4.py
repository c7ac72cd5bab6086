"""PX4 SITL with its own simulator SIH, given the design's airframe through SIH_* parameters.

The shipped ``bin/px4-*`` command links may be plain files (a copy without symlinks), so
the launcher makes real links to ``bin/px4`` in the temporary cwd and puts them first on
PATH; a user's own ``build/px4_sitl_default`` works the same way.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from mavquad.airframe import Airframe

from ..params.upload import AUTOSAVE_WINDOW_S
from .authority import HOVER_THRUST, sih_params
from .launch import SitlMissing, StackProcess, temp_cwd

__all__ = ["Px4Sitl", "px4_root", "stack_params", "stock_params", "READY", "gcs_url",
           "SIH_QUAD"]

READY = r"Ready for takeoff!"
#: PX4's GCS link sends to this port (+ instance); listen with udpin.
GCS_PORT = 14550
BOOT_TIMEOUT_S = 60.0
#: SDLOG_PROFILE bits: 1 default topics, 16 high rate.
SDLOG_PROFILE = 17
#: ``parameters.bson`` unchanged for this long counts as written, s.
SAVE_QUIET_S = 0.5
SAVE_TIMEOUT_S = 15.0


def px4_root(sitl: Path) -> Path:
    """``<sitl>/px4`` (or ``sitl`` itself when it holds ``bin/px4``)."""
    for root in (sitl / "px4", sitl):
        if (root / "bin" / "px4").is_file() and (root / "etc").is_dir():
            return root
    raise SitlMissing(f"no PX4 SITL (bin/px4 and etc/) under {sitl}")


def gcs_url(instance: int = 0) -> str:
    """The connection string that works for PX4's GCS link (first-client rule: udpin)."""
    return f"udpin:127.0.0.1:{GCS_PORT + instance}"


def stack_params(af: Airframe) -> dict[str, float]:
    """Everything besides the design's gains that the check flight sets on PX4.

    SIH_* give the airframe; MPC_THR_HOVER matches the hover thrust; COM_RC_IN_MODE 4 (no
    RC); SDLOG_PROFILE adds the high-rate topics (attitude, its setpoint, angular velocity
    and torque setpoint at their full rate) to the default set, so the ULog itself can be
    checked (it takes effect at the next boot: :meth:`Px4Sitl.restart`). The loop settings
    the design assumes (MC_YAW_TQ_CUTOFF 0) are in the design's export
    (:mod:`sitl_bridge.params.loopsettings`), as a user's upload to a stock vehicle has them.
    """
    return {**sih_params(af), "MPC_THR_HOVER": HOVER_THRUST, "COM_RC_IN_MODE": 4,
            "SDLOG_PROFILE": SDLOG_PROFILE}


#: SIH's own quad (the ``SIH_*`` defaults of PX4 v1.17.0, ../shared/sitl/README.md):
#: what a stock PX4 SITL flies.
SIH_QUAD = {"SIH_IXX": 0.025, "SIH_IYY": 0.025, "SIH_IZZ": 0.03, "SIH_MASS": 1.0,
            "SIH_T_MAX": 5.0, "SIH_Q_MAX": 0.1, "SIH_L_ROLL": 0.2, "SIH_L_PITCH": 0.2,
            "SIH_T_TAU": 0.05, "SIH_KDW": 0.025}


def _sih_physics(p: dict[str, float]) -> tuple[float, ...]:
    """What SIH's parameters make of the vehicle: inertia, mass, lag, damper and the torque
    per unit command (roll, pitch: 2 sqrt(2) L T_MAX; yaw: 4 Q_MAX)."""
    r2 = 2.0 * 2.0 ** 0.5
    return (p["SIH_IXX"], p["SIH_IYY"], p["SIH_IZZ"], p["SIH_MASS"], p["SIH_T_TAU"],
            p["SIH_KDW"], r2 * p["SIH_L_ROLL"] * p["SIH_T_MAX"],
            r2 * p["SIH_L_PITCH"] * p["SIH_T_MAX"], 4.0 * p["SIH_Q_MAX"])


def stock_params(af: Airframe) -> dict[str, float]:
    """What ``autopilot --stock`` sets on PX4 besides the export: nothing where SIH's own
    quad is the design's airframe (the same inertia, mass, lag, damper and torque per unit
    command: ``px4-sih-quad``), else the design's airframe through SIH_*
    (:func:`sih_params`)."""
    want = sih_params(af)
    same = all(abs(a - b) <= 1e-6 * max(1.0, abs(b))
               for a, b in zip(_sih_physics(want), _sih_physics(SIH_QUAD), strict=True))
    return {} if same else want


class Px4Sitl:
    """One PX4 SITL instance in a fresh temporary cwd (stopped by :meth:`stop` or at exit)."""

    def __init__(self, sitl: Path, instance: int = 0, cwd: Path | None = None) -> None:
        self.root = px4_root(sitl)
        self.instance = instance
        self.cwd = cwd or temp_cwd("px4")
        self.proc: StackProcess | None = None

    def start(self, timeout_s: float = BOOT_TIMEOUT_S) -> None:
        """Start and wait for "Ready for takeoff!"."""
        bin_dir = self.cwd / "bin"
        bin_dir.mkdir(exist_ok=True)
        src = self.root / "bin"
        for f in src.iterdir():
            if f.name.startswith("px4") and not (bin_dir / f.name).exists():
                target = f if f.name.endswith(".sh") or f.name == "px4" else src / "px4"
                (bin_dir / f.name).symlink_to(target.resolve())
        env = {"PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}",
               "PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim", "HEADLESS": "1"}
        self.proc = StackProcess("px4", [str(bin_dir / "px4"), "-d", "-i", str(self.instance),
                                         str(self.root / "etc")], self.cwd, env)
        self.proc.wait_for_output(READY, timeout_s)

    def wait_saved(self, changed_at_s: float, timeout_s: float = SAVE_TIMEOUT_S, *,
                   written_after_s: float | None = None) -> bool:
        """Wait until PX4 has written the parameters changed up to ``changed_at_s`` (wall
        clock, ``time.time()``) to ``parameters.bson``; False if it did not within
        ``timeout_s``. ``written_after_s`` (default ``changed_at_s``): a write since then
        counts (an upload's own save request may write before it returns).

        PX4 acknowledges MAV_CMD_PREFLIGHT_STORAGE before it saves, on a worker thread, and
        its autosave runs 0.3-2 s after a change (``src/lib/parameters/autosave.cpp``:
        300 ms delay, at most one save per 2 s); a save still scheduled when PX4 stops is
        lost (no save at shutdown), and the file is rewritten in place. So: past the
        autosave's window after the last change, the file written since ``written_after_s``
        and unchanged over :data:`SAVE_QUIET_S`."""
        path = self.cwd / "parameters.bson"
        since = changed_at_s if written_after_s is None else written_after_s
        deadline = time.monotonic() + timeout_s
        last: tuple[float, int] | None = None
        while time.monotonic() < deadline:
            quiet = time.time() - changed_at_s >= AUTOSAVE_WINDOW_S
            try:
                st = path.stat()
                now = (st.st_mtime, st.st_size)
            except FileNotFoundError:
                now = None
            if quiet and now is not None and now[0] >= since and now[1] > 0 and now == last:
                return True
            last = now
            time.sleep(SAVE_QUIET_S)
        return False

    def restart(self, timeout_s: float = BOOT_TIMEOUT_S) -> None:
        """Stop and start again in the same cwd: parameters.bson is reloaded, and the
        parameters read only at boot (SDLOG_PROFILE) take effect."""
        self.stop()
        self.start(timeout_s)

    @property
    def url(self) -> str:
        """Where to connect."""
        return gcs_url(self.instance)

    def logs(self) -> list[Path]:
        """The ULog files it wrote, oldest first."""
        return sorted((self.cwd / "log").rglob("*.ulg"), key=lambda p: p.stat().st_mtime)

    def stop(self) -> None:
        """Stop it (idempotent)."""
        if self.proc is not None:
            self.proc.stop()
