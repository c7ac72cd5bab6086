"""Parameter work over a telemetry radio beside the same work over loopback (#29).

For each vehicle, our simulated one (UDP) and, when the SITL binaries are there, the real
ArduPilot (its serial port, TCP 5760) and the real PX4 (its GCS link, UDP; restarted before
the radio, since it answers only the first client of a link), the same ``sitl-bridge``
commands a user runs:

* ``params download`` (every parameter), ``--method list`` and, on ArduPilot, ``--method ftp``;
* ``params upload`` of the default design's export with ``--design`` (guarded, verified),
  then of its rollback copy (what a failed upload restores);

once over the vehicle's own port (the baseline) and once through ``sitl-bridge relay
--listen pty`` (57,600 baud 8N1, 30 ms latency, 1 % of air packets lost, a 4 kB buffer),
printing wall seconds and the ratio radio / baseline, each the median of ``--repeat`` runs.

Run:  .venv/bin/python benchmarks/radio_link.py [--repeat 1] [--no-ardupilot] [--no-px4]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import sitl_bridge
from sitl_bridge import procs

REPO = Path(__file__).resolve().parents[1]
DESIGN = REPO / "logs" / "design-px4.json"
RADIO = ("--baud", "57600", "--delay-ms", "30", "--loss", "0.01")


def _run(*args: str) -> float:
    t0 = time.monotonic()
    res = subprocess.run(procs.bridge_command(*args), capture_output=True, text=True,
                         timeout=1800, check=False)
    wall = time.monotonic() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(args)}: exit {res.returncode}: "
                         f"{(res.stderr or res.stdout).strip().splitlines()[-1:]}")
    return wall


@contextmanager
def _radio(to: str, work: Path) -> Iterator[str]:
    dev = work / "radio.dev"
    dev.unlink(missing_ok=True)
    proc = subprocess.Popen(procs.bridge_command("relay", "--listen", "pty", "--to", to,
                                                 *RADIO, "--port-file", str(dev),
                                                 "--exit-with-parent"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        yield str(procs.wait_file_text(dev, proc, 20.0))
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def _median(fn: Callable[[], float], repeat: int) -> float:
    return statistics.median(fn() for _ in range(repeat))


def _rows(name: str, direct: str, to: str, work: Path, flavor: str, methods: list[str],
          repeat: int, between: Callable[[], None] = lambda: None
          ) -> list[tuple[str, float, float]]:
    suffix = ".params" if flavor == "px4" else ".parm"
    exported = work / f"design{suffix}"
    _run("params", "export", str(DESIGN), "--flavor", flavor, "-o", str(exported))
    rows = []

    def work_on(url: str) -> dict[str, float]:
        out: dict[str, float] = {}
        for m in methods:
            out[f"download ({m})"] = _median(lambda m=m: _run(
                "params", "download", "--connect", url, "--method", m, "-o",
                str(work / f"all{suffix}")), repeat)
        out["upload (design, verified)"] = _median(lambda: _run(
            "params", "upload", str(exported), "--connect", url, "--design", str(DESIGN),
            "--allow-out-of-range"), repeat)
        rollback = exported.with_name(f"design.rollback{suffix}")
        out["roll back (its rollback copy)"] = _median(lambda: _run(
            "params", "upload", str(rollback), "--connect", url, "--force",
            "--allow-out-of-range"), repeat)
        return out

    base = work_on(direct)
    between()
    with _radio(to, work) as device:
        radio = work_on(device)
    for what, t_base in base.items():
        rows.append((f"{name}: {what}", t_base, radio[what]))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--no-ardupilot", action="store_true")
    ap.add_argument("--no-px4", action="store_true")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="mavquad-radio-"))
    rows: list[tuple[str, float, float]] = []
    try:
        with sitl_bridge.SimVehicle() as sim:
            rows += _rows("our vehicle (25 parameters)", sim.url, f"127.0.0.1:{sim.port}",
                          work, "px4", ["list"], args.repeat)
        if not args.no_ardupilot:
            from sitl_bridge.errors import SitlMissing
            from sitl_bridge.stacks.ardupilot import ArduPilotSitl
            from sitl_bridge.stacks.launch import sitl_dir

            try:
                stack = ArduPilotSitl(sitl_dir(), sitl_bridge.load_design(DESIGN).airframe)
            except SitlMissing as exc:
                print(f"ArduPilot left out: {exc}", file=sys.stderr)
            else:
                try:
                    stack.start()
                    rows += _rows("real ArduPilot", stack.url, stack.url, work, "ardupilot",
                                  ["list", "ftp"], args.repeat)
                finally:
                    stack.stop()
                    shutil.rmtree(stack.cwd, ignore_errors=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
        if not args.no_px4:
            from sitl_bridge.errors import SitlMissing
            from sitl_bridge.stacks.launch import sitl_dir
            from sitl_bridge.stacks.px4 import Px4Sitl

            try:
                px4 = Px4Sitl(sitl_dir())
            except SitlMissing as exc:
                print(f"PX4 left out: {exc}", file=sys.stderr)
            else:
                try:
                    px4.start()
                    # PX4 answers the first client of its GCS link until it restarts: the
                    # radio (udpout to its 18570) gets a freshly started PX4
                    rows += _rows("real PX4", px4.url, "127.0.0.1:18570", work, "px4",
                                  ["list"], args.repeat, between=px4.restart)
                finally:
                    px4.stop()
                    shutil.rmtree(px4.cwd, ignore_errors=True)
    print(f"radio: {' '.join(RADIO)}; median of {args.repeat}; load {os.getloadavg()[0]:.2f}")
    print(f"{'':52}{'baseline s':>11}{'radio s':>9}{'ratio':>7}")
    for what, t_base, t_radio in rows:
        print(f"{what:<52}{t_base:>11.1f}{t_radio:>9.1f}{t_radio / t_base:>7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
