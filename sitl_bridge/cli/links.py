"""``sitl-bridge relay`` and ``fuzz``: rehearsing bad links and hostile peers."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from ..errors import LinkError
from .common import (
    _EXIT_WITH_PARENT_HELP,
    EXIT_OK,
    _exit_with_parent,
    _serial,
    _serial_args,
    _Stop,
    _write_port,
)

__all__ = ["add_parsers"]


def _cmd_radio(args: argparse.Namespace) -> int:
    """``relay --listen pty``: a telemetry radio on a pseudo-terminal (:mod:`..link.radio`)."""
    from ..link.radio import RadioLink

    try:
        radio = RadioLink(args.to, baud=args.baud, delay_ms=args.delay_ms, loss=args.loss,
                          buffer_bytes=args.buffer_bytes, seed=args.seed)
    except ValueError as exc:
        raise LinkError(str(exc)) from None
    except OSError as exc:
        raise LinkError(f"--to {args.to}: {exc.strerror or exc}") from None
    stop = _Stop()
    if args.exit_with_parent:
        _exit_with_parent()
    if args.port_file:  # the device a ground tool opens, in place of a port
        _write_port(args.port_file, radio.device)
    print(f"sitl-bridge relay: radio on {radio.device} -> {args.to}, {args.baud} baud "
          f"({radio.rate_bytes_s:g} bytes/s each way), delay {args.delay_ms:g} ms, loss "
          f"{args.loss:g} per packet, {args.buffer_bytes} bytes buffered", file=sys.stderr,
          flush=True)
    try:
        radio.run(stop)
    except ConnectionError as exc:
        raise LinkError(f"--to {args.to}: {exc}") from None
    finally:
        radio.close()
        print(f"sitl-bridge relay: {radio.stats.summary()}", flush=True)
    return EXIT_OK


def _cmd_relay(args: argparse.Namespace) -> int:
    from ..link.relay import Impairments, Relay

    if args.listen == "pty":
        return _cmd_radio(args)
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
    link = open_link(args.connect, **_serial(args))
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


def add_parsers(sub: Any) -> None:
    """Add the parser of ``relay`` and ``fuzz`` to the ``sitl-bridge`` subcommands."""
    rl = sub.add_parser("relay", help="a fault-injecting UDP relay to rehearse bad links")
    rl.add_argument("--listen", default="udpin:127.0.0.1:14570",
                    help="udpin:HOST:PORT, or pty: a telemetry radio on a pseudo-terminal "
                    "(its device is printed and written to --port-file)")
    rl.add_argument("--to", default="127.0.0.1:14560",
                    help="the vehicle's HOST:PORT (with --listen pty also tcp:HOST:PORT)")
    rl.add_argument("--baud", type=int, default=57600,
                    help="--listen pty: the serial rate, bit/s (8N1: baud/10 bytes/s each way)")
    rl.add_argument("--buffer-bytes", type=int, default=4096,
                    help="--listen pty: the radio's buffer per direction")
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
    rl.add_argument("--exit-with-parent", action="store_true", help=_EXIT_WITH_PARENT_HELP)
    rl.set_defaults(func=_cmd_relay)
    fz = sub.add_parser("fuzz", help="throw seeded hostile MAVLink frames at a vehicle")
    fz.add_argument("--connect", default="udpout:127.0.0.1:14560", help="the vehicle")
    _serial_args(fz)
    fz.add_argument("--frames", type=int, default=100_000)
    fz.add_argument("--seed", type=int, default=0)
    fz.add_argument("--kinds", help="comma-separated subset of the frame kinds (default: all)")
    fz.set_defaults(func=_cmd_fuzz)
