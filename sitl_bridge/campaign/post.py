"""A warm campaign flight's recording and check, in a child process started before the flight.

One child per warm worker, started with it and kept: its imports (pymavlink, mcap, scipy,
the pole check: about 0.7 s) are paid once, while the worker starts its vehicle. For each
flight the streamer sends, on the child's stdin, the recorder pipe of
:mod:`sitl_bridge.record.child` opened by a START record that also names the flight, and
closed by a :data:`KIND_END` record; the child writes the MCAP as ``sitl-bridge fly
--record`` does. If the flight was flown to its end the child then pole-checks the file and
writes the flight's result row (``flights/<stem>.json``, atomically, last), while the
streamer flies the next flight into the pipe. A flight that was not flown leaves its MCAP as
far as it got and no row: whoever started it reports it.

Run by :mod:`sitl_bridge.campaign.warm` as ``python -m sitl_bridge.campaign.post``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

from mavquad.design import design_from_dict

from ..link.transport import mavlink
from ..record.child import HEADER, KIND_START, RecordForwarder, read_exact, write_record
from ..record.writer import Recorder
from .plan import FlightPlan
from .rows import add_check, add_theory, base_row, write_json_atomically
from .vary import airframe_for

__all__ = ["KIND_END", "PostClient", "main"]

#: The last record of a flight flown to its end (after it, the child checks the flight).
KIND_END = 200


def _copy_until_end(src: IO[bytes], rec: Recorder, parser: Any) -> dict[str, Any] | None:
    """Write every record of the pipe; the :data:`KIND_END` record's JSON (what the streamer
    says of the flight), or None if the pipe ended without it."""
    while True:
        head = read_exact(src, HEADER.size)
        if head is None:
            return None
        kind, log_ns, n = HEADER.unpack(head)
        payload = read_exact(src, n)
        if payload is None:
            return None
        if kind == KIND_END:
            return dict(json.loads(payload))
        try:
            write_record(rec, parser, kind, log_ns, payload)
        except (mavlink.MAVError, ValueError, TypeError, OverflowError):
            continue  # a frame that cannot be represented is left out, not fatal


def check_and_write_row(job: dict[str, Any], mcap: Path, wall_s: float) -> dict[str, Any]:
    """The result row of a flown flight: plan, theory, the pole check of ``mcap``; written
    to ``job['row']`` atomically."""
    from ..check.poles import LogError, check_flight, read_log

    design = design_from_dict(json.loads(Path(job["design_path"]).read_text()),
                              source=job["design_path"])
    plan = FlightPlan(int(job["index"]), dict(job["point"]), int(job["seed"]))
    af = airframe_for(plan.point, design.airframe)
    row = base_row(plan, job.get("cpu"))
    row["wall_s"] = round(wall_s, 3)
    row["warm"] = True
    row["held_periods"] = 0  # a warm flight has no lossy link, so no lockstep timeout
    add_theory(row, design, af)
    try:
        log = read_log(mcap)
        row["failsafes"] = sum(1 for _t, _p, _n, text in log.events
                               if text.startswith("failsafe:"))
        res = check_flight(log, design)
        row["status"], row["verdict"] = "ok", res.verdict
        add_check(row, res)
    except LogError as exc:
        row["status"], row["detail"] = "check-failed", str(exc)
    # exclusive: a flight its supervisor gave up on (a timeout) has its row already
    write_json_atomically(Path(job["row"]), row, exclusive=True)
    return row


class PostClient(RecordForwarder):
    """The streamer's side of the worker's :mod:`sitl_bridge.campaign.post` child: the
    methods of :class:`~sitl_bridge.record.child.RecorderClient`, one flight after another
    on one pipe, and nothing waits at the end of a flight."""

    def __init__(self, cpu_away: bool, on_checked: Any) -> None:
        from ..procs import away_from_us
        from ..record.child import grow_pipe

        self.proc = subprocess.Popen([sys.executable, "-m", "sitl_bridge.campaign.post"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert self.proc.stdin is not None
        if cpu_away:
            away_from_us(self.proc.pid)
        grow_pipe(self.proc.stdin.fileno())
        self._pipe: IO[bytes] = self.proc.stdin
        self.count = 0
        self._last_flush = time.monotonic()
        threading.Thread(target=self._read, args=(on_checked,), daemon=True).start()

    def _read(self, on_checked: Any) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                on_checked(json.loads(line))
            except (json.JSONDecodeError, KeyError, TypeError):
                continue

    @property
    def alive(self) -> bool:
        """The child is running."""
        return self.proc.poll() is None

    def start(self, job: dict[str, Any], design_doc: dict[str, Any], metadata: dict[str, str]
              ) -> None:
        """A flight begins: its START record."""
        from ..record.child import KIND_START

        self._send(KIND_START, json.dumps({"design": design_doc, "metadata": metadata,
                                           "job": job}).encode())

    def _send_framed(self, data: bytes, records: int) -> None:
        from ..errors import RecordingError
        from ..record.child import PIPE_FLUSH_S

        try:
            self._pipe.write(data)
            self.count += records
            now = time.monotonic()
            if now - self._last_flush >= PIPE_FLUSH_S:
                self._pipe.flush()
                self._last_flush = now
        except (BrokenPipeError, ValueError):
            raise RecordingError(f"the recording child {self.proc.pid} stopped") from None

    def finish(self, flown: bool, wall_s: float) -> None:
        """The flight ended (``flown``: to its end, so the child checks it)."""
        self._send(KIND_END, json.dumps({"flown": flown, "wall_s": wall_s}).encode())
        self._pipe.flush()
        self._last_flush = time.monotonic()

    def end(self) -> None:
        """End the pipe: the child finishes what it holds and exits (not waited for)."""
        try:
            self._pipe.close()
        except (BrokenPipeError, OSError):
            pass

    def close(self) -> None:
        """End the pipe and wait for the child to exit."""
        self.end()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def main() -> int:
    """Child entry point: flights one after another on stdin, a line per flight on stdout
    (``{"index": N, "rc": 0}`` once its row is written, rc 2 when it was not flown).

    Its imports come first, while the streamer starts the vehicle (the streamer, which
    imports this module for :class:`PostClient`, does not pay for them)."""

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the streamer decides when a flight ends
    src = sys.stdin.buffer
    while True:
        head = read_exact(src, HEADER.size)
        if head is None:
            return 0  # the worker stopped
        kind, _t, n = HEADER.unpack(head)
        start = json.loads(read_exact(src, n) or b"{}") if kind == KIND_START else {}
        job = start.get("job")
        if not job:
            return 1
        mcap = Path(job["mcap"])
        rec = Recorder(mcap, design_doc=start.get("design"), metadata=start.get("metadata"),
                       flush_interval_s=float(job.get("flush_interval_s", 1.0)))
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        end = _copy_until_end(src, rec, parser)
        rec.close()
        rc = 2
        if end is not None and end.get("flown"):
            check_and_write_row(job, mcap, float(end.get("wall_s", 0.0)))
            rc = 0
        sys.stdout.write(json.dumps({"index": job["index"], "rc": rc}) + "\n")
        sys.stdout.flush()
        if end is None:
            return 0  # the pipe ended mid-flight


if __name__ == "__main__":
    raise SystemExit(main())
