"""The ``sitl-bridge`` command: sim, fly, params, check-log, log, relay, fuzz, campaign,
autopilot, demo.

Thin: parsing, printing and exit codes. Exit codes: 0 done; 1 a pole check FAILed; 2 bad
input (one line naming the culprit); 3 no vehicle heartbeat; 4 the link failed (mid-flight,
mid-upload); 5 the vehicle refused a command or parameter; 6 the flight record could not be
written (a full disk); 130 interrupted.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import __version__
from .errors import BridgeError, LinkError, LinkTimeout, RecordingError, VehicleRefused

EXIT_OK, EXIT_INPUT, EXIT_NO_VEHICLE, EXIT_LINK, EXIT_REFUSED = 0, 2, 3, 4, 5
EXIT_RECORD = 6
DEFAULT_TIMEOUT_S, DEFAULT_RETRIES = 0.25, 20  # as sitl_bridge.upload (not imported: startup)
_SIGNING_HELP = ("MAVLink 2 signing: a 32-byte key file, or a file with a passphrase "
                 "(SHA-256, as MAVProxy)")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> Any:
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see --help)\n")


class _Stop:
    """SIGINT/SIGTERM set a flag the loops poll; the process then ends cleanly."""

    def __init__(self) -> None:
        self.flag = False
        signal.signal(signal.SIGINT, self._set)
        signal.signal(signal.SIGTERM, self._set)

    def _set(self, _signum: int, _frame: Any) -> None:
        self.flag = True

    def __call__(self) -> bool:
        return self.flag


def _pin(cpu: int | None) -> None:
    """Pin this process to one CPU (lockstep peers on one core skip cross-core wake-ups)."""
    if cpu is None:
        return
    try:
        os.sched_setaffinity(0, {cpu})
    except (OSError, ValueError) as exc:
        raise LinkError(f"--cpu {cpu}: cannot pin to that CPU ({exc})") from None


#: ``--cpu any``: leave placement to the scheduler.
CPU_ANY = -1


def _cpu_arg(text: str) -> int:
    if text == "any":
        return CPU_ANY
    try:
        cpu = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a CPU number or 'any'") from None
    if cpu < 0:
        raise argparse.ArgumentTypeError(f"{cpu}: a CPU number is 0 or more")
    return cpu


def _lockstep_cpu(port: int) -> int | None:
    """The CPU a lockstep vehicle and its streamer both choose by default, from the UDP port
    they share: one of the CPUs this process may use, ``port`` modulo their number (two
    flights on two ports tend to use two cores). None on a single CPU."""
    try:
        allowed = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None
    return allowed[port % len(allowed)] if len(allowed) > 1 else None


def _place(cpu: int | None, port: int | None) -> None:
    """``--cpu N`` pins to N, ``--cpu any`` does not pin, no ``--cpu`` pins to
    :func:`_lockstep_cpu` of ``port`` (None: no default placement)."""
    if cpu == CPU_ANY:
        return
    _pin(cpu if cpu is not None else (None if port is None else _lockstep_cpu(port)))


def _raise_interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt


def _key(args: argparse.Namespace) -> bytes | None:
    """The signing key named by ``--signing-key`` (None without one)."""
    from .link import load_signing_key

    path = getattr(args, "signing_key", None)
    return None if path is None else load_signing_key(path)


def _link_counters(link: Any) -> str:
    """What a link refused or could not read, for the summary."""
    sg = link.signing_stats
    text = (f"link: {link.datagrams_rx} datagrams received, {link.bad_frames} bad frames, "
            f"{link.foreign_frames} from other addresses")
    if link.signing_key is not None:
        text += (f", refused by signing: {sg.unsigned} unsigned, {sg.bad_signature} bad "
                 f"signature, {sg.replayed} replayed")
    return text


def _write_port(path: str, port: int) -> None:
    """Say which port was bound (``--listen ...:0``), atomically: a reader sees all or none."""
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(f"{port}\n")
    os.replace(tmp, path)


def _load_design(path: str) -> Any:
    from mavquad.design import design_from_dict
    from mavquad.errors import MavquadError

    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        return design_from_dict(doc, source=str(p))
    except OSError as exc:
        raise LinkError(f"{p}: cannot read design: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise LinkError(f"{p}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except MavquadError as exc:
        raise LinkError(str(exc)) from None


def _cmd_sim(args: argparse.Namespace) -> int:
    from mavquad.airframe import Airframe, load_airframe
    from mavquad.errors import MavquadError

    from .link import open_link
    from .vehicle import Vehicle, VehicleConfig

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


def _parse_init(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise LinkError(f"--init {text!r}: give roll,pitch,yaw in rad, e.g. 0.3,-0.2,0.1") from None
    if len(vals) != 3:
        raise LinkError(f"--init {text!r}: give exactly three angles roll,pitch,yaw (rad)")
    return vals  # type: ignore[return-value]


def _cmd_fly(args: argparse.Namespace) -> int:
    from .fly import fly
    from .link import open_link

    design = _load_design(args.design)
    init = _parse_init(args.init)
    if not (0 < args.rate_hz <= 2000):
        raise LinkError(f"--rate-hz {args.rate_hz} is outside (0, 2000]")
    if args.duration <= 0:
        raise LinkError(f"--duration {args.duration} must be positive")
    if args.telemetry_timeout <= 0:
        raise LinkError(f"--telemetry-timeout {args.telemetry_timeout} must be positive (s)")
    link = open_link(args.connect, signing_key=_key(args))
    try:
        _place(args.cpu, link.endpoint.port)
    except LinkError:
        link.close()
        raise
    recorder = None
    signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        if args.record:
            from .recorder_proc import RecorderClient

            recorder = RecorderClient(args.record, design_doc=design.doc, metadata={
                "mode": args.mode, "rate_hz": str(args.rate_hz), "duration_s": str(args.duration),
                "init_rad": args.init, "connect": args.connect,
                "flush_interval_s": str(args.flush_interval)},
                flush_interval_s=args.flush_interval)
        res = fly(design, link, mode=args.mode, duration_s=args.duration, init=init,
                  rate_hz=args.rate_hz, heartbeat_timeout_s=args.heartbeat_timeout,
                  progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True),
                  recorder=recorder, upload_params=not args.no_upload,
                  telemetry_timeout_s=args.telemetry_timeout,
                  excitation=0.0 if args.no_excitation else None,
                  resets=() if args.no_resets else None)
    except RecordingError:
        recorder = None  # it has stopped; the error says where the file ends
        raise
    finally:
        print(_link_counters(link), file=sys.stderr)
        link.close()
        if recorder is not None:
            recorder.close()
            print(f"flight recorded to {args.record} ({recorder.count} messages)",
                  file=sys.stderr)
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


def _cmd_params(args: argparse.Namespace) -> int:
    return int(args.params_func(args))


def _params_export(args: argparse.Namespace) -> int:
    from .gains import export_paramfile
    from .paramfile import format_of, write_params

    design = _load_design(args.design)
    format_of(args.output)
    pf, issues = export_paramfile(design, args.flavor, __version__)
    for issue in issues:
        print(f"sitl-bridge params export: {'error' if args.strict else 'warning'}: {issue}",
              file=sys.stderr)
    if issues and args.strict:
        print(f"sitl-bridge params export: --strict: {len(issues)} value(s) out of range, "
              "nothing written", file=sys.stderr)
        return EXIT_INPUT
    write_params(args.output, pf)
    print(f"{len(pf.values)} {args.flavor} parameters written to {args.output}")
    for name, value in pf.values.items():
        print(f"  {name:<16} {value:.7g}")
    return EXIT_OK


def _params_upload(args: argparse.Namespace) -> int:
    from mavquad.design import design_hash

    from .link import open_link
    from .paramfile import read_params
    from .upload import rollback_path_for, upload

    path = Path(args.file)
    pf = read_params(path)
    design = _load_design(args.design) if args.design else None
    if design is not None:
        want = pf.header_value("mavquad design sha256")
        if want and want != design_hash(design.doc):
            print(f"sitl-bridge params upload: warning: {path} was exported from design "
                  f"{want[:12]}..., not from {args.design}", file=sys.stderr)
    link = open_link(args.connect, signing_key=_key(args))
    try:
        report = upload(link, pf, design=design, force=args.force,
                        allow_out_of_range=args.allow_out_of_range, timeout_s=args.timeout,
                        retries=args.retries, rollback_path=rollback_path_for(path),
                        progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True))
    finally:
        link.close()
    print(report.table())
    print(report.message)
    if report.ok:
        return EXIT_OK
    if report.failure_kind == "link" or any(o.state in ("unknown", "restore-failed")
                                            for o in report.outcomes):
        return EXIT_LINK
    return EXIT_REFUSED


def _params_download(args: argparse.Namespace) -> int:
    from .link import open_link
    from .paramfile import format_of, write_params
    from .upload import download_all, identify

    format_of(args.output)
    link = open_link(args.connect, signing_key=_key(args))

    def progress(n: int, total: int) -> None:
        print(f"\r  {n}/{total} parameters", end="", file=sys.stderr, flush=True)

    try:
        info = identify(link, args.heartbeat_timeout)
        pf = download_all(link, info, args.timeout, args.retries, progress)
    finally:
        link.close()
    print(file=sys.stderr)
    pf.comments = [f"downloaded by sitl-bridge {__version__} from {info.flavor} vehicle "
                   f"sysid {info.sysid} compid {info.compid}"]
    write_params(args.output, pf)
    print(f"{len(pf.values)} parameters written to {args.output}")
    return EXIT_OK


#: check-log's exit code when the log cannot decide (0 PASS, 1 FAIL, 2 unusable input).
EXIT_INCONCLUSIVE = 3


def _cmd_check_log(args: argparse.Namespace) -> int:
    from .logcheck import LogError, check_flight, format_table, plot_check
    from .logs.convert import load_flight_log

    design = _load_design(args.design) if args.design else None
    try:
        log, facts = load_flight_log(args.file)
        if facts is not None:  # a real stack's log: precheck first (sitl_bridge.logs)
            return _check_real(args, log, facts, design)
        res = check_flight(log, design)
    except LogError as exc:
        print(f"sitl-bridge check-log: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    if res.recovered:
        print(f"sitl-bridge check-log: warning: {res.notes[0]}", file=sys.stderr)
    if args.plot:
        plot_check(res, args.plot)
    if args.json:
        print(json.dumps(res.to_json(), indent=2))
    else:
        print(format_table(res))
    return {"PASS": EXIT_OK, "FAIL": 1}.get(res.verdict, EXIT_INCONCLUSIVE)


#: check-log's exit code when the log cannot decide.
EXIT_INCONCLUSIVE = 3


def _check_real(args: argparse.Namespace, log: Any, facts: Any, design: Any) -> int:
    from mavquad.airframe import load_airframe
    from mavquad.errors import MavquadError

    from .logcheck import plot_check
    from .logs.realcheck import INCONCLUSIVE, check_real_log, format_real

    try:
        af = load_airframe(args.airframe) if args.airframe else None
    except MavquadError as exc:
        raise LinkError(str(exc)) from None
    res = check_real_log(log, facts, design, af)
    if args.plot and res.check is not None:
        plot_check(res.check, args.plot)
    elif args.plot:
        print(f"sitl-bridge check-log: no plot written: {res.verdict}, nothing identified",
              file=sys.stderr)
    print(json.dumps(res.to_json(), indent=2) if args.json else format_real(res))
    if res.verdict == INCONCLUSIVE:
        return EXIT_INCONCLUSIVE
    return EXIT_OK if res.verdict == "PASS" else 1


def _cmd_log(args: argparse.Namespace) -> int:
    return int(args.log_func(args))


def _log_info(args: argparse.Namespace) -> int:
    from .logcheck import LogError
    from .logs.convert import load_flight_log

    try:
        log, facts = load_flight_log(args.file)
    except LogError as exc:
        print(f"sitl-bridge log info: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    clean = ("closed cleanly" if log.closed_cleanly else
             f"NOT closed cleanly (read {log.recovered_bytes} of {log.total_bytes} bytes)")
    vspan = float(log.t_state_s[-1] - log.t_state_s[0]) if log.t_state_s.size else 0.0
    print(f"{log.path}: {log.duration_s:.2f} s of log time ({vspan:.2f} s of vehicle time), "
          f"{sum(log.counts.values())} messages, {clean}")
    print(f"{'channel':<36}{'messages':>10}{'rate (Hz, log time)':>21}")
    for topic in sorted(log.counts):
        span = (log.last_ns[topic] - log.first_ns[topic]) / 1e9
        rate = (log.counts[topic] - 1) / span if span > 0 else 0.0
        print(f"{topic:<36}{log.counts[topic]:>10}{rate:>21.1f}")
    d = log.metadata.get("mavquad.design")
    if d:
        print(f"design {d.get('design_hash', '?')[:16]}... (tool {d.get('tool_version')}): "
              f"desired {d.get('desired_poles')}, gamma {d.get('gamma')}, radius "
              f"{d.get('radius')}, airframe {d.get('airframe')}")
    else:
        print("no design recorded")
    f = log.metadata.get("mavquad.flight")
    if f:
        print("flight: " + ", ".join(f"{k} {v}" for k, v in f.items()))
    notes = [(t, name, text) for t, _pub, name, text in log.events
             if name in ("link", "watchdog") or "failsafe" in text or "setpoints back" in text
             or "disarmed" in text]
    for t, name, text in notes:  # what the link did to the flight
        print(f"  {(t - log.events[0][0]) / 1e9:8.2f} s  {name}: {text}")
    if facts is not None:
        from .logs.convert import format_facts

        print(format_facts(facts, log))
    return EXIT_OK


def _log_import(args: argparse.Namespace) -> int:
    from mavquad.airframe import load_airframe
    from mavquad.errors import MavquadError

    from .logcheck import LogError
    from .logs.convert import import_log

    design = _load_design(args.design).doc if args.design else None
    try:
        af = load_airframe(args.airframe) if args.airframe else None
    except MavquadError as exc:
        raise LinkError(str(exc)) from None
    try:
        rep = import_log(args.file, args.output, design_doc=design, airframe=af)
    except LogError as exc:
        print(f"sitl-bridge log import: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    extra = "" if rep.channels < 0 else (f" ({rep.channels} channels, {rep.state_samples} "
                                         f"states, {rep.torque_samples} controller outputs)")
    print(f"{rep.messages} messages imported to {args.output}{extra}")
    for note in rep.notes:
        print(f"note: {note}")
    return EXIT_OK


def _cmd_relay(args: argparse.Namespace) -> int:
    from .relay import Impairments, Relay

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
        from .fuzz import GROUND_MESSAGES, VEHICLE_MESSAGES, hostile_frames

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
    from .fuzz import KINDS, VEHICLE_MESSAGES, hostile_frames, throw_at_vehicle
    from .link import open_link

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
    from .campaign import CampaignConfig, prepare, run_campaign, stop_all
    from .campaign_report import write_report

    design_path = Path(args.design)
    _load_design(args.design)  # one clear line for a bad design, before any cluster starts
    if args.workers is not None and args.workers < 1:
        raise LinkError(f"--workers {args.workers} must be at least 1")
    cfg = CampaignConfig(args.flights, args.vary, args.seed, args.sampler, args.duration,
                         _parse_init(args.init), args.timeout, warm=not args.cold)
    out = Path(args.out)
    prepare(cfg, design_path, out)  # a DIR of another campaign is refused before any cluster
    client = cluster = None
    try:
        if args.scheduler == "none":
            pass
        else:
            from dask.distributed import Client, LocalCluster

            if args.scheduler:
                try:
                    client = Client(args.scheduler, timeout=args.connect_timeout)
                except (OSError, TimeoutError) as exc:
                    raise LinkError(f"--scheduler {args.scheduler}: cannot connect ({exc})"
                                    ) from None
            else:
                # warm: two tasks per worker, so a flight's check overlaps the next flight
                cluster = LocalCluster(n_workers=args.workers or (os.cpu_count() or 1),
                                       threads_per_worker=2 if cfg.warm else 1, processes=False,
                                       dashboard_address=None)
                client = Client(cluster)
        where = ("this process, no Dask" if client is None else
                 args.scheduler or f"LocalCluster, {len(client.scheduler_info()['workers'])} "
                 "workers")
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
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    s = write_report(out, cfg, design, dims, rows)
    print(f"{s['checked']} of {s['flights']} flights checked: PASS {s['passed']}, FAIL "
          f"{s['failed']}, crashed {s['crashed']}, timed out {s['timeout']}; theory and flight "
          f"agree on {s['theory']['agree']}")
    print(f"report: {out / 'report.md'}, {out / 'results.csv'}, {out / 'poles.png'}")
    return EXIT_OK


def _cmd_autopilot(args: argparse.Namespace) -> int:
    from .stacks.autopilot import EXIT_CODES, run_autopilot
    from .stacks.launch import install_signal_handlers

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
    design = _load_design(args.design)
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
    from .demo import run_demo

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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sitl-bridge``."""
    p = _Parser(prog="sitl-bridge", description="Carry a mavquad design into MAVLink stacks")
    p.add_argument("--version", action="version", version=f"sitl-bridge {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("sim", help="run the simulated MAVLink quadrotor")
    s.add_argument("--listen", default="udpin:127.0.0.1:14560",
                   help="the API link (the bridge, scripts)")
    s.add_argument("--gcs", action="append", default=[],
                   help="a ground-station link, e.g. udpout:127.0.0.1:14550 for QGroundControl "
                   "or udpin:127.0.0.1:14550 for MAVProxy --master=udpout:...; repeatable")
    s.add_argument("--airframe", help="airframe TOML (default: Table I)")
    s.add_argument("--physics-hz", type=int, default=1000)
    s.add_argument("--lockstep", action="store_true",
                   help="advance one control period per received setpoint")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--noise", choices=("default", "none"), default="default")
    s.add_argument("--flavor", choices=("px4", "ardupilot"), default="px4")
    s.add_argument("--stats", help="write run statistics (JSON) here at exit")
    s.add_argument("--signing-key", metavar="FILE", help=_SIGNING_HELP)
    s.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="start with this parameter value (repeatable), e.g. SIM_NOISE_ATT=0.002")
    s.add_argument("--port-file", help="write the port bound by --listen here (use port 0 to "
                   "let the system choose a free one)")
    s.add_argument("--lockstep-timeout-ms", type=float, default=0.0,
                   help="lockstep: after this much silence advance one period holding the last "
                   "setpoint, as a lost packet does (0: wait for every tick)")
    s.add_argument("--strict-params", action="store_true",
                   help="refuse PARAM_SET values outside the documented ranges, and NaN/inf "
                   "(default: accept what the flavor's real stack accepts)")
    s.add_argument("--cpu", type=_cpu_arg, help="pin to this CPU, or 'any' (default in "
                   "lockstep: the CPU the streamer picks too, from the port: both on one core)")
    s.set_defaults(func=_cmd_sim)
    f = sub.add_parser("fly", help="fly a design against a MAVLink vehicle")
    f.add_argument("--design", required=True)
    f.add_argument("--connect", default="udpout:127.0.0.1:14560")
    f.add_argument("--mode", choices=("offboard", "onboard"), default="offboard")
    f.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    f.add_argument("--init", default="0.3,-0.2,0.1", help="initial roll,pitch,yaw (rad)")
    f.add_argument("--rate-hz", type=float, default=250.0)
    f.add_argument("--record", help="record the flight to this MCAP file")
    f.add_argument("--flush-interval", type=float, default=1.0,
                   help="longest time between recorded chunks reaching the disk, s")
    f.add_argument("--no-upload", action="store_true",
                   help="onboard: fly the vehicle's current parameters (do not upload K)")
    f.add_argument("--no-excitation", action="store_true",
                   help="offboard, recorded: do not add the known 0.5 %% PRBS excitation that "
                   "lets check-log resolve the poles")
    f.add_argument("--no-resets", action="store_true",
                   help="recorded: one transient from --init, not four (further resets to "
                   "set initial conditions at equal shares of the flight)")
    f.add_argument("--trace", help="write the received states to this CSV")
    f.add_argument("--heartbeat-timeout", type=float, default=5.0)
    f.add_argument("--telemetry-timeout", type=float, default=1.0,
                   help="stop streaming when ATTITUDE is stale this long, s (a link outage "
                   "shorter than this is ridden out; the vehicle fails safe meanwhile)")
    f.add_argument("--signing-key", metavar="FILE", help=_SIGNING_HELP)
    f.add_argument("--cpu", type=_cpu_arg, help="pin to this CPU, or 'any' (default: the "
                   "CPU a lockstep vehicle on that port picks, so both share one core)")
    f.set_defaults(func=_cmd_fly)
    pp = sub.add_parser("params", help="export, upload and download parameters")
    psub = pp.add_subparsers(dest="params_command", required=True, parser_class=_Parser)
    pe = psub.add_parser("export", help="write a design's gains as PX4 or ArduPilot parameters")
    pe.add_argument("design")
    pe.add_argument("--flavor", choices=("px4", "ardupilot"), default="px4")
    pe.add_argument("-o", "--output", required=True, help="FILE.params (QGC) or FILE.parm")
    pe.add_argument("--strict", action="store_true", help="out-of-range values are errors")
    pe.set_defaults(func=_cmd_params, params_func=_params_export)
    pu = psub.add_parser("upload", help="set parameters on a vehicle, verified, with rollback")
    pu.add_argument("file")
    pu.add_argument("--connect", default="udpout:127.0.0.1:14560")
    pu.add_argument("--design", help="the design the file flies (checked before sending)")
    pu.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help="per request, s")
    pu.add_argument("--retries", type=int, default=DEFAULT_RETRIES,
                    help="tries per request (a dead link is declared after timeout x retries)")
    pu.add_argument("--signing-key", metavar="FILE", help=_SIGNING_HELP)
    pu.add_argument("--force", action="store_true",
                    help="upload even outside the certified box or without --design")
    pu.set_defaults(func=_cmd_params, params_func=_params_upload)
    pu.add_argument("--allow-out-of-range", action="store_true",
                    help="upload values outside the stack's documented ranges (the real "
                    "stacks accept them; refused by default)")
    pd = psub.add_parser("download", help="read every parameter into a file")
    pd.add_argument("--connect", default="udpout:127.0.0.1:14560")
    pd.add_argument("-o", "--output", required=True)
    pd.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S)
    pd.add_argument("--retries", type=int, default=DEFAULT_RETRIES)
    pd.add_argument("--signing-key", metavar="FILE", help=_SIGNING_HELP)
    pd.add_argument("--heartbeat-timeout", type=float, default=5.0)
    pd.set_defaults(func=_cmd_params, params_func=_params_download)
    ck = sub.add_parser("check-log", help="identify a flight's poles and compare with its design")
    ck.add_argument("file")
    ck.add_argument("--design", help="compare with this design instead of the recorded one")
    ck.add_argument("--json", action="store_true")
    ck.add_argument("--plot", help="write designed vs identified poles to this PNG")
    ck.add_argument("--airframe", help="airframe TOML of the vehicle that flew a real-stack "
                    "log (default: the design's, else Table I)")
    ck.set_defaults(func=_cmd_check_log)
    lg = sub.add_parser("log", help="inspect or import flight logs")
    lsub = lg.add_subparsers(dest="log_command", required=True, parser_class=_Parser)
    li = lsub.add_parser("info", help="duration, channels, design, clean close")
    li.add_argument("file")
    li.set_defaults(func=_cmd_log, log_func=_log_info)
    lim = lsub.add_parser("import", help="convert a PX4 .ulg, ArduPilot .bin or MAVLink "
                          ".tlog to MCAP (format by content)")
    lim.add_argument("file")
    lim.add_argument("-o", "--output", required=True)
    lim.add_argument("--design", help="attach this design to the log")
    lim.add_argument("--airframe", help="airframe TOML: controller output in N m too")
    lim.set_defaults(func=_cmd_log, log_func=_log_import)
    rl = sub.add_parser("relay", help="a fault-injecting UDP relay to rehearse bad links")
    rl.add_argument("--listen", default="udpin:127.0.0.1:14570")
    rl.add_argument("--to", default="127.0.0.1:14560", help="the vehicle's HOST:PORT")
    rl.add_argument("--loss", type=float, default=0.0, help="probability a datagram is lost")
    rl.add_argument("--delay-ms", type=float, default=0.0)
    rl.add_argument("--jitter-ms", type=float, default=0.0, help="uniform +- around the delay")
    rl.add_argument("--duplicate", type=float, default=0.0)
    rl.add_argument("--reorder", type=float, default=0.0)
    rl.add_argument("--seed", type=int, default=0)
    rl.add_argument("--blackout", action="append", default=[], metavar="START:DURATION",
                    help="drop everything for DURATION s from START s after start (repeatable)")
    rl.add_argument("--fuzz-down", type=int, default=0, metavar="N",
                    help="inject N hostile frames towards the client, as from the vehicle")
    rl.add_argument("--fuzz-up", type=int, default=0, metavar="N",
                    help="inject N hostile frames towards the vehicle")
    rl.add_argument("--fuzz-rate", type=float, default=10_000.0,
                    help="frames/s injected, at most (a busy relay sends fewer)")
    rl.add_argument("--port-file", help="write the port bound by --listen here")
    rl.add_argument("--fuzz-after", type=float, default=0.0,
                    help="start injecting this many s after the first client datagram")
    rl.set_defaults(func=_cmd_relay)
    fz = sub.add_parser("fuzz", help="throw seeded hostile MAVLink frames at a vehicle")
    fz.add_argument("--connect", default="udpout:127.0.0.1:14560", help="the vehicle")
    fz.add_argument("--frames", type=int, default=100_000)
    fz.add_argument("--seed", type=int, default=0)
    fz.add_argument("--kinds", help="comma-separated subset of the frame kinds (default: all)")
    fz.set_defaults(func=_cmd_fuzz)
    cp = sub.add_parser("campaign", help="many lockstep flights over a sampled uncertainty set, "
                        "on Dask, with a fleet report")
    cp.add_argument("--design", required=True)
    cp.add_argument("--flights", type=int, default=20)
    cp.add_argument("--vary", default="ixx=10%,iyy=10%,izz=10%",
                    help="NAME=P%% or NAME=LO:HI, comma-separated; names: ixx iyy izz arm "
                    "omega_r noise lag loss (see sitl_bridge.vary); 'certified' is the design's "
                    "certified physical set, 'certified*F' that set F times as wide")
    cp.add_argument("--seed", type=int, default=0)
    cp.add_argument("--sampler", choices=("lhs", "sobol"), default="lhs")
    cp.add_argument("--scheduler", help="tcp://HOST:8786 of a running Dask scheduler "
                    "(default: a LocalCluster here; 'none': a plain loop, no Dask)")
    cp.add_argument("--workers", type=int, help="LocalCluster workers (default: one per CPU)")
    cp.add_argument("--out", default="out/campaign")
    cp.add_argument("--duration", type=float, default=10.0, help="simulated s per flight")
    cp.add_argument("--init", default="0.3,-0.2,0.1", help="initial roll,pitch,yaw (rad)")
    cp.add_argument("--timeout", type=float, default=120.0, help="wall s per flight")
    cp.add_argument("--connect-timeout", type=float, default=10.0,
                    help="s to reach --scheduler")
    cp.add_argument("--no-pin", action="store_true",
                    help="do not pin each worker's flights to the CPU of its slot number")
    cp.add_argument("--cold", action="store_true",
                    help="start a vehicle and a streamer for every flight (default: warm "
                    "workers keep theirs across loss-free flights)")
    cp.set_defaults(func=_cmd_campaign)
    ap = sub.add_parser("autopilot", help="fly a design on a real PX4 or ArduPilot SITL, "
                        "record it and check its poles")
    ap.add_argument("--stack", choices=("px4", "ardupilot"), required=True)
    ap.add_argument("--design", required=True)
    ap.add_argument("--out", required=True, help="folder for summary.json, MCAP and logs")
    ap.add_argument("--sitl", help="folder holding px4/ and ardupilot/ (default: "
                    "$MAVQUAD_SITL_DIR, else <repo>/../shared/sitl)")
    ap.add_argument("--rate-p-scale", type=float, default=1.0,
                    help="scale the uploaded rate P gains (rehearse a mistuned vehicle)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="upload this value too (replaces the exported one; repeatable)")
    ap.set_defaults(func=_cmd_autopilot)
    dm = sub.add_parser("demo", help="design, export, fly twice, record, check, report")
    dm.add_argument("--out", default="out")
    dm.set_defaults(func=_cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sitl-bridge``; returns the exit code."""
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print(f"sitl-bridge {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`| head`): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (BridgeError, OSError) as exc:
        if isinstance(exc, BridgeError):
            text = str(exc)
        else:
            text = f"{exc.filename or ''}: {exc.strerror}"
        print(f"sitl-bridge {args.command}: error: {text}", file=sys.stderr)
        return _exit_code(exc)


def _exit_code(exc: BaseException) -> int:
    """The exit code of an error: which failure it was, for scripts."""
    if isinstance(exc, RecordingError):
        return EXIT_RECORD
    if isinstance(exc, LinkTimeout):
        return EXIT_NO_VEHICLE if "no heartbeat" in str(exc) else EXIT_LINK
    if isinstance(exc, VehicleRefused):
        return EXIT_REFUSED
    if isinstance(exc, BridgeError):
        return EXIT_INPUT
    return EXIT_LINK


if __name__ == "__main__":
    raise SystemExit(main())
