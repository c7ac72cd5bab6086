"""One flight's result row: what was planned, what flew, what the check said; written
atomically, read back on a rerun (a flight with a row is not flown again)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from mavquad.airframe import Airframe
from mavquad.design import LoadedDesign

from .plan import FlightPlan, predicted_poles

__all__ = ["write_json_atomically", "base_row", "add_check", "add_theory", "CSV_FIELDS",
           "load_results"]


def write_json_atomically(path: Path, doc: dict[str, Any], *, exclusive: bool = False
                           ) -> bool:
    """Write ``doc`` to ``path`` whole or not at all; ``exclusive``: only if no file is there
    (a row the supervisor wrote, e.g. a timeout, stays final). Returns whether it wrote."""
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
    tmp = Path(name)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(json.dumps(doc, indent=1) + "\n")
        if not exclusive:
            os.replace(tmp, path)
            return True
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
        return True
    finally:
        tmp.unlink(missing_ok=True)


def base_row(plan: FlightPlan, cpu: int | None) -> dict[str, Any]:
    """The result row of a flight before it is flown: what was planned, no outcome yet."""
    return {"index": plan.index, **{f"vary_{k}": v for k, v in plan.point.items()},
            "seed": plan.seed, "cpu": cpu, "status": "", "verdict": "", "detail": "",
            "mcap": f"flights/{plan.stem}.mcap"}


def add_check(row: dict[str, Any], res: Any) -> None:
    poles = res.identification.poles
    row["ident_poles"] = [[float(p.real), float(p.imag)] for p in poles]
    row["rightmost_re"] = float(np.max(poles.real)) if poles.size else math.nan
    row["max_retained_error"] = max((m["error"] for m in res.matches), default=math.nan)
    row["residue_max_re"] = max((r["pole"][0] for r in res.residues), default=math.nan)
    # each retained pole: designed, identified and its sigma (poles.png zooms on these)
    row["retained"] = [{"designed": list(m["designed"]), "identified": list(m["identified"]),
                        "sigma": float(m["sigma"])} for m in res.matches
                       if m["designed"] is not None]
    row["radius_ok"] = res.radius_ok
    row["gamma_ok"] = res.gamma_ok
    # did the flight land on its own plant's predicted poles (each within 3 sigma)?
    pred = [complex(*p) for p in row["pred_poles"]]
    dist = []
    for m in res.matches:
        ident = complex(*m["identified"])
        near = min(pred, key=lambda p: abs(p - complex(*m["designed"])))
        dist.append(abs(ident - near) / max(m["sigma"], 1e-9))
    row["pred_match"] = bool(dist) and max(dist) <= 3.0
    row["pred_distance_sigma"] = max(dist, default=math.nan)
    if res.notes:
        row["detail"] = "; ".join(res.notes)


def add_theory(row: dict[str, Any], design: LoadedDesign, af: Airframe) -> None:
    """The sampled plant's predicted poles, and whether they keep the design's promise."""
    pred = predicted_poles(design, af)
    row["pred_poles"] = [[float(p.real), float(p.imag)] for p in pred]
    left = list(pred)
    worst = 0.0
    for d in design.desired:
        j = int(np.argmin([abs(p - d) for p in left]))
        worst = max(worst, abs(left[j] - d))
        left.pop(j)
    row["pred_error"] = float(worst)
    row["pred_ok"] = bool(worst <= design.radius and all(p.real < design.gamma for p in left))


CSV_FIELDS = ("index", "status", "verdict", "seed", "wall_s", "rightmost_re",
              "max_retained_error", "residue_max_re", "radius_ok", "gamma_ok", "pred_ok",
              "pred_error", "pred_match", "pred_distance_sigma", "held_periods", "failsafes",
              "mcap", "detail")


def load_results(out: Path) -> dict[int, dict[str, Any]]:
    """Every finished flight's row under ``out/flights`` (by index)."""
    rows: dict[int, dict[str, Any]] = {}
    for p in sorted((out / "flights").glob("flight_*.json")):
        if p.name.count(".") != 1:
            continue  # stats files
        try:
            row = json.loads(p.read_text())
            rows[int(row["index"])] = row
        except (OSError, json.JSONDecodeError, KeyError, ValueError):
            continue  # half-written by a killed run: flown again
    return rows
