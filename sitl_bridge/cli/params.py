"""``sitl-bridge params export|upload|download``: parsing and printing over
:mod:`sitl_bridge.api.core`."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from ..api import core as api
from ..api import params as api_params
from .common import (
    _SIGNING_HELP,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT_S,
    EXIT_INPUT,
    EXIT_LINK,
    EXIT_OK,
    EXIT_REFUSED,
    _key,
    _Parser,
    _serial,
    _serial_args,
)


def _cmd_params(args: argparse.Namespace) -> int:
    return int(args.params_func(args))


def _params_export(args: argparse.Namespace) -> int:
    from ..params.files import format_of
    from ..params.guard import failed_certificate

    design = api.load_design(args.design)
    format_of(args.output)
    ex = api_params.export_params(design, args.flavor)
    why = failed_certificate(design)
    if why is not None:
        print(f"sitl-bridge params export: warning: {args.design}: the design's certificate "
              f"FAILED ({why}): these gains are not guaranteed to keep its promise (an upload "
              "with --design refuses them without --force)", file=sys.stderr)
    for issue in ex.issues:
        print(f"sitl-bridge params export: {'error' if args.strict else 'warning'}: {issue}",
              file=sys.stderr)
    if ex.issues and args.strict:
        print(f"sitl-bridge params export: --strict: {len(ex.issues)} value(s) out of range, "
              "nothing written", file=sys.stderr)
        return EXIT_INPUT
    api_params.save_params(ex, args.output)
    print(f"{len(ex.values)} {args.flavor} parameters written to {args.output}")
    for name, value in ex.values.items():
        print(f"  {name:<16} {value:.7g}")
    return EXIT_OK


def _params_upload(args: argparse.Namespace) -> int:
    from mavquad.design import design_hash

    from ..params.upload import rollback_path_for

    path = Path(args.file)
    pf = api_params.load_params(path)
    design = api.load_design(args.design) if args.design else None
    if design is not None:
        want = pf.header_value("mavquad design sha256")
        if want and want != design_hash(design.doc):
            print(f"sitl-bridge params upload: warning: {path} was exported from design "
                  f"{want[:12]}..., not from {args.design}", file=sys.stderr)
    with api.connect(args.connect, signing_key=_key(args), **_serial(args)) as conn:
        report = api_params.upload_params(conn, pf, design=design, force=args.force,
                            allow_out_of_range=args.allow_out_of_range, timeout_s=args.timeout,
                            retries=args.retries, rollback_path=rollback_path_for(path),
                            progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True))
    print(report.table())
    print(report.message)
    if report.ok:
        return EXIT_OK
    if report.failure_kind == "link" or any(o.state in ("unknown", "restore-failed")
                                            for o in report.outcomes):
        return EXIT_LINK
    return EXIT_REFUSED


def _params_download(args: argparse.Namespace) -> int:
    from ..params.files import ParamFile, format_of

    format_of(args.output)
    if args.defaults is not None:
        format_of(args.defaults)
        if args.method == "list":
            print("sitl-bridge params download: error: --defaults needs MAVFTP (PARAM_VALUE "
                  "carries no default): use --method auto or ftp", file=sys.stderr)
            return EXIT_INPUT

    def progress(n: int, total: int) -> None:
        print(f"\r  {n}/{total} parameters", end="", file=sys.stderr, flush=True)

    with api.connect(args.connect, signing_key=_key(args), **_serial(args)) as conn:
        t0 = time.monotonic()
        pf = api_params.download_params(conn, method=args.method,
                          with_defaults=args.defaults is not None, timeout_s=args.timeout,
                          retries=args.retries, heartbeat_timeout_s=args.heartbeat_timeout,
                          progress=progress)
        took_s = time.monotonic() - t0
    print(file=sys.stderr)
    if pf.fallback:
        print(f"sitl-bridge params download: MAVFTP not used ({pf.fallback}); downloaded "
              "with PARAM_REQUEST_LIST", file=sys.stderr)
    if args.defaults is not None and pf.defaults is None:
        print("sitl-bridge params download: error: the vehicle sent no defaults (they come "
              "only through MAVFTP, from an ArduPilot 4.1 or later); nothing written",
              file=sys.stderr)
        return EXIT_REFUSED
    api_params.save_params(pf, args.output)
    how = "MAVFTP @PARAM/param.pck" if pf.method == "ftp" else "PARAM_REQUEST_LIST"
    print(f"{len(pf.values)} parameters written to {args.output} ({how}, {took_s:.2f} s)")
    if args.defaults is not None and pf.defaults is not None:
        defaults = ParamFile(dict(pf.defaults), dict(pf.types), [
            f"defaults of the parameters in {Path(args.output).name}: {pf.comments[0]}"],
            pf.sysid, pf.compid)
        api_params.save_params(defaults, args.defaults)
        print(f"{len(defaults.values)} defaults written to {args.defaults}")
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    """The parsers of ``params export|upload|download``."""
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
    _serial_args(pu)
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
    _serial_args(pd)
    pd.add_argument("-o", "--output", required=True)
    pd.add_argument("--method", choices=("auto", "ftp", "list"), default="auto",
                    help="ftp: MAVFTP @PARAM/param.pck (ArduPilot 4.1+; exit 5 where the "
                    "vehicle does not serve it, 4 when it stops answering); list: "
                    "PARAM_REQUEST_LIST; auto (default): MAVFTP on ArduPilot, else or when "
                    "refused or unanswered the list")
    pd.add_argument("--defaults", metavar="FILE",
                    help="also write the firmware's defaults (through MAVFTP) to FILE, in "
                    "the same format")
    pd.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S)
    pd.add_argument("--retries", type=int, default=DEFAULT_RETRIES)
    pd.add_argument("--signing-key", metavar="FILE", help=_SIGNING_HELP)
    pd.add_argument("--heartbeat-timeout", type=float, default=5.0)
    pd.set_defaults(func=_cmd_params, params_func=_params_download)
