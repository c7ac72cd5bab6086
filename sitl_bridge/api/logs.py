"""The public API of the bridge for flight logs and campaigns: import, check, campaign.

What ``sitl-bridge log import``, ``check-log`` and ``campaign`` do, as functions returning
result objects; the work is done by :mod:`sitl_bridge.logs.convert`,
:mod:`sitl_bridge.check.poles`, :mod:`sitl_bridge.logs.realcheck` and
:mod:`sitl_bridge.campaign.run`. Errors: :class:`~sitl_bridge.check.poles.LogError` (a
:class:`~sitl_bridge.errors.BridgeError` and ``ValueError``) for a log that cannot be read,
:class:`~sitl_bridge.errors.InputError` for a bad setting or design.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import InputError, LinkError
from .core import _design

if TYPE_CHECKING:
    from mavquad.airframe import Airframe
    from mavquad.design import LoadedDesign

    from ..check.poles import CheckResult
    from ..logs.convert import ImportReport
    from ..logs.realcheck import RealCheck

__all__ = ["PoleCheck", "LogCheck", "check_log", "import_log", "CampaignTable",
           "run_campaign"]

Progress = Callable[[str], None]


def _airframe(airframe: Airframe | str | Path | None) -> Airframe | None:
    if airframe is None or not isinstance(airframe, (str, Path)):
        return airframe
    from mavquad.airframe import load_airframe
    from mavquad.errors import MavquadError

    try:
        return load_airframe(airframe)
    except MavquadError as exc:
        raise InputError(str(exc)) from None


@dataclass(frozen=True)
class PoleCheck:
    """One designed closed-loop pole against the pole identified from the log.

    Attributes
    ----------
    designed : complex or None
        The design's pole, rad/s (None: a residue pole, which must lie left of gamma).
    identified : complex
        The pole identified from the flight, rad/s.
    error_rad_s : float or None
        Distance between them, rad/s (None for a residue).
    sigma_rad_s : float
        Standard error of the identified pole, rad/s.
    bound_rad_s : tuple of float
        (lo, hi): the error (or real part, for a residue) at ``z`` sigma either way, rad/s.
    status : str
        "inside" / "outside" / "undecided" the retention radius; "left" / "right" /
        "undecided" of gamma for a residue.
    """

    designed: complex | None
    identified: complex
    error_rad_s: float | None
    sigma_rad_s: float
    bound_rad_s: tuple[float, float]
    status: str


def _poles(check: CheckResult | None) -> list[PoleCheck]:
    if check is None:
        return []
    out = [PoleCheck(None if m["designed"] is None else complex(*m["designed"]),
                     complex(*m["identified"]), float(m["error"]), float(m["sigma"]),
                     (float(m["bound"][0]), float(m["bound"][1])), str(m["status"]))
           for m in check.matches]
    out += [PoleCheck(None, complex(*r["pole"]), None, float(r["sigma"]),
                      (float(r["bound"][0]), float(r["bound"][1])), str(r["status"]))
            for r in check.residues]
    return out


@dataclass(frozen=True)
class LogCheck:
    """The verdict of a pole check of one log (``sitl-bridge check-log``).

    Attributes
    ----------
    path : pathlib.Path
        The log.
    verdict : str
        "PASS", "FAIL" or "INCONCLUSIVE".
    reasons : list of str
        Why the verdict is what it is (undecided or violating poles, failed pre-checks).
    poles : list of PoleCheck
        Each designed pole with the identified one and its bounds (empty when nothing was
        identified).
    warnings : list of str
        What the reader had to work around (a log not closed cleanly).
    result : CheckResult or RealCheck
        Everything the check found, for the curious (a RealCheck for real-stack logs).
    """

    path: Path
    verdict: str
    reasons: list[str]
    poles: list[PoleCheck]
    warnings: list[str]
    result: CheckResult | RealCheck

    @property
    def passed(self) -> bool:
        """The verdict is PASS."""
        return self.verdict == "PASS"

    @property
    def identified(self) -> CheckResult | None:
        """The identification of our own check (None: a real-stack log where nothing was
        identified)."""
        from ..check.poles import CheckResult

        return self.result if isinstance(self.result, CheckResult) else self.result.check

    @property
    def promise(self) -> str:
        """Did the design's promise hold on what flew: "kept", "missed" or "undecided"
        (every retained pole within the radius of its desired pole and the residues left of
        gamma, at 3 sigma). PASS means "kept" with the model valid."""
        return self.result.promise

    @property
    def model_validity(self) -> str:
        """Does the model explain this flight: "explained", "not explained" or
        "undecided". A verdict is INCONCLUSIVE unless it is "explained"."""
        return self.result.model_validity

    def to_json(self) -> dict[str, Any]:
        """The ``check-log --json`` document (a dict of JSON types)."""
        return self.result.to_json()

    def plot(self, path: str | Path) -> Path:
        """Write designed vs identified poles, the gamma line and the radius circles (PNG).

        Parameters
        ----------
        path : str or pathlib.Path
            The PNG to write.

        Returns
        -------
        pathlib.Path
            ``path``.

        Raises
        ------
        InputError
            Nothing was identified (a real-stack log the precheck stopped).
        """
        from ..check.poles import CheckResult
        from ..check.report import plot_cascade, plot_check

        check = self.identified
        if check is not None:
            plot_check(check, path)
        elif self.plottable and not isinstance(self.result, CheckResult):
            real = self.result
            assert real.radius is not None
            assert real.gamma is not None
            plot_cascade(real.cascade, real.radius, real.gamma, self.verdict, path)
        else:
            raise InputError(f"{self.path}: no plot: {self.verdict}, nothing identified")
        return Path(path)

    @property
    def plottable(self) -> bool:
        """Something was identified, so :meth:`plot` has poles to draw."""
        from ..check.poles import CheckResult

        if self.identified is not None:
            return True
        real = self.result
        return (not isinstance(real, CheckResult) and real.radius is not None
                and real.gamma is not None and any(a.fit is not None for a in real.cascade))


def check_log(path: str | Path, *, design: LoadedDesign | str | Path | None = None,
              airframe: Airframe | str | Path | None = None) -> LogCheck:
    """Identify a flight's closed-loop poles from its log and compare them with its design.

    Parameters
    ----------
    path : str or pathlib.Path
        Our MCAP flight record, or a real stack's ``.ulg`` / ``.bin`` / ``.tlog`` (or its
        MCAP import).
    design : LoadedDesign or str or pathlib.Path, optional
        Compare with this design instead of the one recorded in the log.
    airframe : Airframe or str or pathlib.Path, optional
        The vehicle that flew a real-stack log (default: the design's, else Table I).

    Returns
    -------
    LogCheck
        Verdict, reasons, poles with their bounds; ``to_json()``, ``plot(path)``.

    Raises
    ------
    LogError
        The file is not a log we read, or holds no usable flight.
    """
    from ..check.poles import check_flight
    from ..logs.convert import load_flight_log

    d = None if design is None else _design(design)
    log, facts = load_flight_log(path)
    if facts is not None:  # a real stack's log: precheck first (sitl_bridge.logs)
        from ..logs.realcheck import check_real_log

        real = check_real_log(log, facts, d, _airframe(airframe))
        poles = _poles(real.check) + [  # the cascade fit's decisions (setpoint as input)
            PoleCheck(d.designed, d.identified, d.error if d.kind == "retained" else None,
                      d.sigma, (d.bound_lo, d.bound_hi), d.status)
            for ax in real.cascade for d in ax.verdict.poles]
        return LogCheck(Path(path), real.verdict, list(real.to_json()["reasons"]), poles, [],
                        real)
    res = check_flight(log, d)
    warnings = [res.notes[0]] if res.recovered and res.notes else []
    return LogCheck(Path(path), res.verdict, list(res.reasons), _poles(res), warnings, res)


def import_log(path: str | Path, out: str | Path, *,
               design: LoadedDesign | str | Path | None = None,
               airframe: Airframe | str | Path | None = None,
               progress: Progress | None = None) -> ImportReport:
    """Convert a PX4 ``.ulg``, ArduPilot ``.bin`` or MAVLink ``.tlog`` to MCAP.

    The format is chosen by content. The output is written whole or not at all.

    Parameters
    ----------
    path : str or pathlib.Path
        The log.
    out : str or pathlib.Path
        The MCAP to write.
    design : LoadedDesign or str or pathlib.Path, optional
        Attach this design (then ``check_log(out)`` needs no ``design``).
    airframe : Airframe or str or pathlib.Path, optional
        Also write the controller output in N m.
    progress : callable, optional
        One line when the import starts and one when it is done.

    Returns
    -------
    ImportReport
        ``fmt``, ``messages``, ``channels``, ``state_samples``, ``torque_samples``, ``notes``.

    Raises
    ------
    LogError
        Not a log we read, or the output cannot be written.
    """
    from ..logs.convert import import_log as _import

    doc = None if design is None else _design(design).doc
    af = _airframe(airframe)
    say = progress or (lambda _m: None)
    say(f"importing {path}")
    rep = _import(path, out, design_doc=doc, airframe=af)
    say(f"{rep.messages} messages written to {out}")
    return rep


@dataclass(frozen=True)
class CampaignTable:
    """What a campaign flew and found (``sitl-bridge campaign``).

    Attributes
    ----------
    rows : list of dict
        One per flight, by index: the sampled values (``ixx`` as a fraction of nominal...),
        ``status`` ("ok", "crashed", "timeout"), ``verdict``, identified poles (rad/s),
        theory's verdict; the columns of ``results.csv``.
    summary : dict
        ``flights``, ``checked``, ``passed``, ``failed``, ``crashed``, ``timeout`` and
        ``theory`` (agreement of theory and flight).
    out : pathlib.Path
        The campaign folder (``report.md``, ``results.csv``, ``poles.png``, ``flights/``).
    """

    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    out: Path
    columns: list[str] = field(default_factory=list)

    @property
    def report(self) -> Path:
        """The Markdown report."""
        return self.out / "report.md"

    @property
    def results_csv(self) -> Path:
        """The table as CSV."""
        return self.out / "results.csv"


@contextmanager
def campaign_client(scheduler: str | None, workers: int | None, *, warm: bool = True,
                    connect_timeout_s: float = 10.0) -> Iterator[tuple[Any, str]]:
    """The Dask client a campaign runs on, and a phrase saying where (internal to the CLI).

    ``scheduler``: None starts a LocalCluster here, "none" runs in this process without
    Dask, else the ``tcp://HOST:PORT`` of a running scheduler. Both are closed at the end.
    """
    if workers is not None and workers < 1:
        raise InputError(f"workers={workers}: must be at least 1")
    client = cluster = None
    try:
        if scheduler != "none":
            from dask.distributed import Client, LocalCluster

            if scheduler:
                try:
                    client = Client(scheduler, timeout=connect_timeout_s)
                except (OSError, TimeoutError) as exc:
                    raise LinkError(f"--scheduler {scheduler}: cannot connect ({exc})"
                                    ) from None
            else:
                # warm: two tasks per worker, so a flight's check overlaps the next flight
                cluster = LocalCluster(n_workers=workers or (os.cpu_count() or 1),
                                       threads_per_worker=2 if warm else 1, processes=False,
                                       dashboard_address=None)
                client = Client(cluster)
        where = ("this process, no Dask" if client is None else
                 scheduler or f"LocalCluster, {len(client.scheduler_info()['workers'])} "
                 "workers")
        yield client, where
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def campaign_table(out: Path, cfg: Any, design: LoadedDesign, dims: Any,
                   rows: list[dict[str, Any]]) -> CampaignTable:
    """Write a flown campaign's report and return its table (internal to the CLI)."""
    from ..campaign.report import write_report

    s = write_report(out, cfg, design, dims, rows)
    cols = list(dict.fromkeys(k for row in rows for k in row))
    return CampaignTable(rows, s, out, cols)


def run_campaign(design: LoadedDesign | str | Path, out: str | Path, *, flights: int = 20,
                 vary: str = "certified", seed: int = 0, sampler: str = "lhs",
                 duration_s: float = 10.0,
                 init_rad: tuple[float, float, float] = (0.3, -0.2, 0.1),
                 timeout_s: float = 120.0, warm: bool = True, scheduler: str | None = "none",
                 workers: int | None = None, pin: bool = True,
                 progress: Progress | None = None) -> CampaignTable:
    """Fly many lockstep flights over a sampled uncertainty set and report the fleet.

    A rerun with the same settings and ``out`` resumes: flights already done are kept.

    Parameters
    ----------
    design : LoadedDesign or str or pathlib.Path
        The design every flight flies.
    out : str or pathlib.Path
        The campaign folder (refused if it holds another campaign).
    flights : int
        How many flights.
    vary : str
        What varies: ``NAME=P%`` or ``NAME=LO:HI``, comma-separated (names ``ixx iyy izz arm
        omega_r noise lag loss``), or ``certified`` / ``certified*F`` (the design's certified
        physical set, F times as wide).
    seed : int
        Seed of the sample.
    sampler : {"lhs", "sobol"}
        Latin hypercube or Sobol points.
    duration_s : float
        Simulated s per flight.
    init_rad : tuple of float
        Initial roll, pitch, yaw, rad.
    timeout_s : float
        Wall s per flight before it counts as timed out.
    warm : bool
        Keep a vehicle and streamer per worker across loss-free flights (faster).
    scheduler : str or None
        "none" (default): in this process, no Dask; None: a Dask LocalCluster here;
        ``tcp://HOST:8786``: a running Dask scheduler.
    workers : int, optional
        LocalCluster workers (default one per CPU).
    pin : bool
        Pin each worker's flights to one CPU.
    progress : callable, optional
        Called with a one-line tally after each flight.

    Returns
    -------
    CampaignTable
        Rows by flight, the summary, and where the report is.

    Raises
    ------
    CampaignError, InputError, LinkError
        Another campaign in ``out``, a bad setting or design, an unreachable scheduler.
    """
    from ..campaign.plan import CampaignConfig
    from ..campaign.run import prepare
    from ..campaign.run import run_campaign as _run

    if workers is not None and workers < 1:
        raise InputError(f"workers={workers}: must be at least 1")
    out_p = Path(out)
    cfg = CampaignConfig(flights, vary, seed, sampler, duration_s, init_rad, timeout_s,
                         warm=warm)
    with tempfile.TemporaryDirectory(prefix="mavquad-campaign-") as tmp:
        if isinstance(design, (str, Path)):
            design_path = Path(design)
            _design(design_path)  # one clear line for a bad design, before any cluster
        else:
            from mavquad.api import write_atomic

            design_path = write_atomic(Path(tmp) / "design.json",
                                       json_text(design.doc))
        prepare(cfg, design_path, out_p)
        with campaign_client(scheduler, workers, warm=warm) as (client, _where):
            d, dims, rows = _run(client, cfg, design_path, out_p, pin=pin, progress=progress)
    return campaign_table(out_p, cfg, d, dims, rows)


def json_text(doc: dict[str, Any]) -> str:
    """A design document as ``design.json`` text (internal)."""
    import json

    return json.dumps(doc, indent=2) + "\n"
