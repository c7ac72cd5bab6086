"""Warm campaign workers (#15): a warm worker's tenth flight is, bit for bit in lockstep, a
fresh worker's first flight of the same plan; nothing of one flight leaks into the next."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from mavquad.design import design_from_dict
from sitl_bridge.campaign.plan import CampaignConfig, plan_flights
from sitl_bridge.campaign.warm import close_warm, run_flight_warm

#: Every varied quantity a warm worker sets between flights (loss flies cold).
SPEC = "ixx=10%,iyy=10%,izz=10%,arm=5%,omega_r=-0.6:0.6,noise=0.5:2,lag=0.015:0.025"
#: What a flight is: the telemetry the streamer fed back, its state and its torque.
FLIGHT_TOPICS = ("/state", "/torque_setpoint", "/mavlink/ATTITUDE")


def _flight(mcap: Path, duration_s: float) -> list[tuple[str, int, bytes]]:
    """Topic, vehicle time (ns) and data of every message of the flight itself (an ATTITUDE
    the vehicle sends after the disarm may or may not reach the log before it closes)."""
    out = []
    with open(mcap, "rb") as fh:
        for _s, ch, msg in make_reader(fh).iter_messages(topics=list(FLIGHT_TOPICS)):
            if ch.topic.startswith("/mavlink/"):  # vehicle time is in the data
                t_ns = int(json.loads(msg.data)["time_boot_ms"]) * 1_000_000
            else:
                t_ns = msg.publish_time
            if t_ns <= duration_s * 1e9:
                out.append((ch.topic, t_ns, bytes(msg.data)))
    return out


def test_tenth_warm_flight_is_a_fresh_workers_first(design_json: Path, tmp_path: Path) -> None:
    text = design_json.read_text()
    cfg = CampaignConfig(10, SPEC, seed=5, duration_s=4.0)
    _dims, plans = plan_flights(cfg, design_from_dict(json.loads(text)))
    dirs = {n: tmp_path / n for n in ("warm", "fresh")}
    for d in dirs.values():
        (d / "flights").mkdir(parents=True)
        (d / "design.json").write_text(text)
    try:
        rows = [run_flight_warm(p, cfg, text, str(dirs["warm"]), name="w") for p in plans]
        first = run_flight_warm(plans[9], cfg, text, str(dirs["fresh"]), name="f")
    finally:
        assert close_warm() == 2
    assert [r["status"] for r in [*rows, first]] == ["ok"] * 11, [r["detail"] for r in rows]
    assert all(r["warm"] for r in rows)
    tenth = _flight(dirs["warm"] / "flights" / "flight_0009.mcap", cfg.duration_s)
    fresh = _flight(dirs["fresh"] / "flights" / "flight_0009.mcap", cfg.duration_s)
    assert len(tenth) > 3 * 900  # 4 s at 250 Hz, three topics
    assert tenth == fresh  # the same bytes, the same vehicle times
    ninth = _flight(dirs["warm"] / "flights" / "flight_0008.mcap", cfg.duration_s)
    assert ninth != tenth  # another sample, another seed: another flight
    assert first["rightmost_re"] == rows[9]["rightmost_re"]  # and the same check


def test_the_warm_streamer_does_not_import_what_only_its_children_need() -> None:
    """The streamer starts its vehicle and its recording child before anything heavy: the
    pole check (scipy's optimiser) is the child's to import, the campaign sampler (scipy.stats,
    0.5 s) the client's."""
    import subprocess
    import sys

    # the streamer's modules and what serve() imports itself
    probe = ("import sys, sitl_bridge.campaign.warm, sitl_bridge.campaign.post, "
             "sitl_bridge.cli, sitl_bridge.link.client, sitl_bridge.fly, "
             "sitl_bridge.link.transport; "
             "print(sorted(m for m in ('scipy.stats', 'scipy.optimize', "
             "'sitl_bridge.check.poles') if m in sys.modules))")
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=60, check=True)
    assert run.stdout.strip() == "[]"
