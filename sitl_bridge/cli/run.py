"""The ``sitl-bridge`` commands that run things: sim, fly, relay, fuzz, campaign, autopilot,
demo (parsing and printing; the work is behind :mod:`sitl_bridge.api.core` and the modules it uses).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import signal
import sys
import time
from pathlib import Path

from ..api import core as api
from ..errors import LinkError
from .common import (
    EXIT_OK,
    _exit_with_parent,
    _key,
    _parse_init,
    _place,
    _raise_interrupt,
    _Stop,
    _write_port,
)


def _cmd_sim(args: argparse.Namespace) -> int:
    from mavquad.airframe import Airframe, load_airframe
    from mavquad.errors import MavquadError

    from ..link.transport import open_link
    from ..sim import Vehicle, VehicleConfig

    try:
        af = Airframe.paper() if args.airframe is None else load_airframe(args.airframe)
    except MavquadError as exc:
        raise LinkError(str(exc)) from None
    if args.physics_hz < 50 or args.physics_hz > 20000:
        raise LinkError(f"--physics-hz {args.physics_hz} is outside 50-20000")
    key = _key(args)
    links = [open_link(args.listen, source_system=1, source_component=1, signing_key=key)]
    try:
        links += [open_link(url, source_system=1, source_component=1, signing_key=key)
                  for url in args.gcs]
    except LinkError:
        for lk in links:
            lk.close()
        raise
    if args.lockstep_timeout_ms < 0:
        raise LinkError(f"--lockstep-timeout-ms {args.lockstep_timeout_ms} must be >= 0")
    cfg = VehicleConfig(af, args.flavor, args.physics_hz, args.lockstep, args.seed,
                        args.noise == "default", args.lockstep_timeout_ms / 1000.0,
                        strict_params=args.strict_params)
    veh = Vehicle(cfg, links)
    bound = int(links[0].sock.getsockname()[1])
    try:
        _place(args.cpu, bound if args.lockstep else None)
    except LinkError:
        for lk in links:
            lk.close()
        raise
    for text in args.param:
        name, sep, value = text.partition("=")
        why = "give NAME=VALUE" if not sep else ""
        if not why:
            try:
                i = veh.params.index.get(name.strip())
                if i is None:
                    why = f"unknown parameter {name.strip()!r}"
                else:
                    why = veh.params.set(name.strip(), float(value),
                                         veh.params.defs[i].ptype)
            except ValueError:
                why = f"{value!r} is not a number"
        if why:
            for lk in links:
                lk.close()
            raise LinkError(f"--param {text!r}: {why}")
    stop = _Stop()
    if args.exit_with_parent:
        _exit_with_parent()
    if args.port_file:  # written last: bound, configured and stopping cleanly on SIGTERM
        _write_port(args.port_file, bound)
    print(f"sitl-bridge sim: {args.flavor} quadrotor on {', '.join([args.listen, *args.gcs])} "
          f"({'lockstep' if args.lockstep else 'real time'}, {args.physics_hz} Hz physics"
          f"{', signed' if key else ''})",
          file=sys.stderr, flush=True)
    try:
        veh.run(stop)
    finally:
        if args.stats:
            lat = sorted(veh.stats.latency_us)
            st = veh.stats
            Path(args.stats).write_text(json.dumps({
                "sim_s": veh.t_s, "steps": st.steps, "setpoints": st.setpoints,
                "bad_setpoints": st.bad_setpoints, "stale_setpoints": st.stale_setpoints,
                "commands": st.commands, "params_set": st.params_set,
                "params_refused": st.params_refused, "failsafes": st.failsafes,
                "handler_errors": st.handler_errors, "bad_frames": veh.bad_frames,
                "held_periods": st.held_periods,
                "datagrams_rx": sum(lk.datagrams_rx for lk in links),
                "signing": {k: sum(getattr(lk.signing_stats, k) for lk in links)
                            for k in ("unsigned", "bad_signature", "replayed", "accepted")},
                "state_finite": all(math.isfinite(v) for v in veh.state),
                "latency_us": lat}) + "\n")
        print(veh.summary(), flush=True)
        for lk in links:
            lk.close()
    return EXIT_OK



def _cmd_fly(args: argparse.Namespace) -> int:
    from ..params.guard import failed_certificate

    design = api.load_design(args.design)
    why = failed_certificate(design)
    if why is not None:
        print(f"sitl-bridge fly: warning: {args.design}: the design's certificate FAILED "
              f"({why}): the flight shows what these gains do, not a certified design",
              file=sys.stderr, flush=True)
    init = _parse_init(args.init)
    if not (0 < args.rate_hz <= 2000):
        raise LinkError(f"--rate-hz {args.rate_hz} is outside (0, 2000]")
    if args.duration <= 0:
        raise LinkError(f"--duration {args.duration} must be positive")
    if args.telemetry_timeout <= 0:
        raise LinkError(f"--telemetry-timeout {args.telemetry_timeout} must be positive (s)")
    with api.connect(args.connect, signing_key=_key(args)) as conn:
        _place(args.cpu, conn.link.endpoint.port)
        signal.signal(signal.SIGTERM, _raise_interrupt)
        recorded: list[int] = []
        try:
            flight = api.fly_design(
                design, conn, mode=args.mode, duration_s=args.duration, init_rad=init,
                rate_hz=args.rate_hz, record=args.record or None,
                flush_interval_s=args.flush_interval, metadata={"init_rad": args.init},
                upload_params=not args.no_upload, heartbeat_timeout_s=args.heartbeat_timeout,
                telemetry_timeout_s=args.telemetry_timeout,
                excitation=0.0 if args.no_excitation else None,
                resets=() if args.no_resets else None,
                progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True),
                on_recorded=lambda _p, n: recorded.append(n))
        finally:
            print(conn.counters(), file=sys.stderr)
            for n in recorded:  # after the counters, as before the API existed
                print(f"flight recorded to {args.record} ({n} messages)", file=sys.stderr)
    res = flight.result
    print(res.summary())
    if args.trace:
        with open(args.trace, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", "phi_rad", "p_rad_s", "theta_rad", "q_rad_s", "psi_rad",
                        "r_rad_s"])
            for t, x in zip(res.t_s, res.x, strict=True):
                w.writerow([f"{t:.6f}", *(f"{v:.9g}" for v in x)])
        print(f"trace written to {args.trace}")
    return EXIT_OK



def _cmd_relay(args: argparse.Namespace) -> int:
    from ..link.relay import Impairments, Relay

    host, sep, port = args.to.rpartition(":")
    if not sep or not port.isdigit():
        raise LinkError(f"--to {args.to!r}: give HOST:PORT of the vehicle")
    blackouts = []
    for text in args.blackout:
        at, sep, dur = text.partition(":")
        try:
            blackouts.append((float(at), float(dur)))
        except ValueError:
            raise LinkError(f"--blackout {text!r}: give START:DURATION in s, e.g. 5:2") from None
        if not sep:
            raise LinkError(f"--blackout {text!r}: give START:DURATION in s, e.g. 5:2")
    inject = {}
    if args.fuzz_down or args.fuzz_up:
        from ..link.fuzz import GROUND_MESSAGES, VEHICLE_MESSAGES, hostile_frames

        if args.fuzz_rate <= 0:
            raise LinkError(f"--fuzz-rate {args.fuzz_rate} must be positive (frames/s)")
        if args.fuzz_down:
            inject["down"] = hostile_frames(args.seed, args.fuzz_down, messages=GROUND_MESSAGES,
                                            src_system=1, src_component=1, target_system=255)
        if args.fuzz_up:
            inject["up"] = hostile_frames(args.seed + 1, args.fuzz_up,
                                          messages=VEHICLE_MESSAGES)
    try:
        imp = Impairments(args.loss, args.delay_ms, args.jitter_ms, args.duplicate,
                          args.reorder, tuple(blackouts))
        relay = Relay(args.listen, (host, int(port)), imp, args.seed, inject=inject,
                      inject_rate_per_s=args.fuzz_rate, inject_after_s=args.fuzz_after)
    except ValueError as exc:
        raise LinkError(str(exc)) from None
    except OSError as exc:
        raise LinkError(f"{args.listen}: {exc.strerror}") from None
    stop = _Stop()
    if args.exit_with_parent:
        _exit_with_parent()
    if args.port_file:  # written once SIGTERM stops the relay cleanly
        _write_port(args.port_file, relay.front.getsockname()[1])
    print(f"sitl-bridge relay: {args.listen} -> {args.to}, loss {imp.loss:g}, delay "
          f"{imp.delay_ms:g} +- {imp.jitter_ms:g} ms, duplicate {imp.duplicate:g}, reorder "
          f"{imp.reorder:g}", file=sys.stderr, flush=True)
    try:
        relay.run(stop)
    finally:
        relay.close()
        print(f"sitl-bridge relay: {relay.stats.summary()}", flush=True)
    return EXIT_OK


def _cmd_fuzz(args: argparse.Namespace) -> int:
    from ..link.fuzz import KINDS, VEHICLE_MESSAGES, hostile_frames, throw_at_vehicle
    from ..link.transport import open_link

    kinds = KINDS if args.kinds is None else tuple(k.strip() for k in args.kinds.split(","))
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        raise LinkError(f"--kinds: unknown {', '.join(bad)}; choose from {', '.join(KINDS)}")
    if args.frames <= 0:
        raise LinkError(f"--frames {args.frames} must be positive")
    link = open_link(args.connect)
    t0 = time.monotonic()
    try:
        frames = hostile_frames(args.seed, args.frames, messages=VEHICLE_MESSAGES, kinds=kinds)
        counts, answered = throw_at_vehicle(
            link, frames, progress=lambda n: print(f"\r  {n}/{args.frames} frames", end="",
                                                    file=sys.stderr, flush=True))
    finally:
        link.close()
    print(file=sys.stderr)
    wall = time.monotonic() - t0
    print(f"sitl-bridge fuzz: {sum(counts.values())} hostile frames (seed {args.seed}) sent to "
          f"{args.connect} in {wall:.1f} s; the vehicle answered all {answered} PINGs between "
          "them")
    print("  " + ", ".join(f"{k} {n}" for k, n in counts.items()))
    return EXIT_OK


def _cmd_campaign(args: argparse.Namespace) -> int:
    from ..api.logs import campaign_client, campaign_table
    from ..campaign.run import CampaignConfig, prepare, run_campaign, stop_all

    design_path = Path(args.design)
    api.load_design(args.design)  # one clear line for a bad design, before any cluster starts
    if args.workers is not None and args.workers < 1:
        raise LinkError(f"--workers {args.workers} must be at least 1")
    cfg = CampaignConfig(args.flights, args.vary, args.seed, args.sampler, args.duration,
                         _parse_init(args.init), args.timeout, warm=not args.cold)
    out = Path(args.out)
    prepare(cfg, design_path, out)  # a DIR of another campaign is refused before any cluster
    with campaign_client(args.scheduler, args.workers, warm=cfg.warm,
                         connect_timeout_s=args.connect_timeout) as (client, where):
        print(f"sitl-bridge campaign: {args.flights} flights on {where}; results in {out}",
              file=sys.stderr, flush=True)
        signal.signal(signal.SIGTERM, _raise_interrupt)
        try:
            tty = sys.stderr.isatty()  # a terminal gets one line redrawn, a log one per flight
            design, dims, rows = run_campaign(
                client, cfg, design_path, out, pin=not args.no_pin,
                progress=lambda line: print(f"\r  {line}" if tty else f"  {line}",
                                            end="" if tty else "\n", file=sys.stderr,
                                            flush=True))
        except KeyboardInterrupt:
            stop_all()
            print(f"\nsitl-bridge campaign: interrupted; the flights done are kept in {out}: "
                  "the same command resumes", file=sys.stderr)
            raise
        print(file=sys.stderr)
    s = campaign_table(out, cfg, design, dims, rows).summary
    print(f"{s['checked']} of {s['flights']} flights checked: PASS {s['passed']}, FAIL "
          f"{s['failed']}, crashed {s['crashed']}, timed out {s['timeout']}; theory and flight "
          f"agree on {s['theory']['agree']}")
    print(f"report: {out / 'report.md'}, {out / 'results.csv'}, {out / 'poles.png'}")
    return EXIT_OK


def _cmd_autopilot(args: argparse.Namespace) -> int:
    from ..stacks.autopilot import EXIT_CODES, run_autopilot
    from ..stacks.launch import install_signal_handlers

    if not (math.isfinite(args.rate_p_scale) and 0 < args.rate_p_scale <= 10):
        raise LinkError(f"--rate-p-scale {args.rate_p_scale} must be in (0, 10]")
    overrides = {}
    for text in args.param:
        name, sep, value = text.partition("=")
        try:
            overrides[name.strip()] = float(value)
        except ValueError:
            raise LinkError(f"--param {text!r}: give NAME=VALUE with a number") from None
        if not sep or not name.strip() or not math.isfinite(overrides[name.strip()]):
            raise LinkError(f"--param {text!r}: give NAME=VALUE with a finite number")
    design = api.load_design(args.design)
    install_signal_handlers()
    verdict, summary = run_autopilot(
        args.stack, design, Path(args.out), sitl=args.sitl, rate_p_scale=args.rate_p_scale,
        overrides=overrides,
        say=lambda m: print(f"  {m}", file=sys.stderr, flush=True))
    for ax in summary["axes"]:
        i, p = ax["identified_dominant"], ax["predicted_dominant"]
        print(f"{ax['axis']:<6} identified {i[0]:.3f}{i[1]:+.3f}i  predicted {p[0]:.3f}"
              f"{p[1]:+.3f}i  distance {ax['distance']:.3f} (sigma {ax['sigma']:.3f})  "
              f"{ax['verdict']}; design's poles {ax['promise']} (lag only "
              f"{ax['lag_only_distance']:.3f} away)")
    print(f"verdict: {verdict} ({args.stack}; summary in {Path(args.out) / 'summary.json'})")
    return EXIT_CODES[verdict]


def _cmd_demo(args: argparse.Namespace) -> int:
    from ..demo import run_demo

    out = Path(args.out)
    signal.signal(signal.SIGTERM, _raise_interrupt)  # stop and clean up, as on Ctrl-C
    try:
        res = run_demo(out, lambda m: print(f"sitl-bridge demo: {m}", file=sys.stderr,
                                            flush=True))
    except RuntimeError as exc:  # a step that failed says which and why, in one line
        print(f"sitl-bridge demo: error: {exc}", file=sys.stderr)
        return 1
    for mode, f in res["flights"].items():
        print(f"{mode}: {f['summary']}")
        print(f"{mode}: pole check {f['check'].verdict}")
    print(f"done in {res['seconds']:.1f} s; everything is in {out}/:")
    for what, path in res["files"].items():
        print(f"  {what:<20} {path}")
    ok = all(f["check"].verdict == "PASS" for f in res["flights"].values())
    return EXIT_OK if ok else 1

