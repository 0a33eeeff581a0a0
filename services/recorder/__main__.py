"""python -m services.recorder {record,info,replay,recover,export} ..."""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import threading
from pathlib import Path

from common import service
from common.bus import add_bus_args, bus_from_args
from common.errors import KinbotError
from common.recording import RecordingError, recover, summarise
from services.recorder.record import SHUTDOWN_TIMEOUT_S, RecorderConfig, record
from services.recorder.replay import ENCODING, Checker, remap, replay


def _cmd_record(args: argparse.Namespace) -> int:
    if args.keys:
        args.set.append(f"keys={args.keys}")
    return service.run_service(
        "recorder",
        RecorderConfig,
        lambda cfg, ctx: record(cfg, ctx, args.out),
        args,
        shutdown_timeout_s=SHUTDOWN_TIMEOUT_S,
    )


def _cmd_info(args: argparse.Namespace) -> int:
    s = summarise(args.file, verify=args.verify)
    for note in s["notes"]:
        print(note, file=sys.stderr)
    if args.json:
        print(json.dumps(s))
        return 0
    print(
        f"{s['file']}: {s['messages']} messages, {s['duration_s']:.2f} s, {s['chunks']} chunks, "
        f"{s['bytes'] / 1e6:.2f} MB ({s['bytes_per_s'] / 1e6:.3f} MB/s), "
        f"from {s['recorded_at']} UTC"
    )
    if len(s["parts"]) > 1:
        print(f"parts: {', '.join(s['parts'])}")
    print(f"schemas: {', '.join(s['schemas']) or '-'}")
    print(f"{'key':<40} {'schema':<16} {'messages':>9} {'rate Hz':>9} {'kB/s':>9}")
    for c in s["channels"]:
        enc = "" if c["encoding"] == ENCODING else f"  (encoded as {c['encoding']}, not {ENCODING})"
        print(
            f"{c['key']:<40} {c['schema'] or '-':<16} {c['messages']:>9} {c['rate_hz']:>9.2f}"
            f" {c['bytes_per_s'] / 1e3:>9.1f}{enc}"
        )
    total = sum(c["bytes_per_s"] for c in s["channels"])
    print(f"{'total (messages; the file adds its index)':<76} {total / 1e3:>9.1f}")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    rules = []
    for r in args.remap:
        old, sep, new = r.partition("=")
        if not sep:
            raise SystemExit(f"--remap expects OLD=NEW, got {r!r}")
        rules.append((old, new))
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    s = summarise(args.file)  # refuse a missing or unreadable file before connecting
    foreign = [c for c in s["channels"] if c["encoding"] != ENCODING]
    if s["messages"] and sum(c["messages"] for c in foreign) == s["messages"]:
        what = ", ".join(sorted({c["encoding"] for c in foreign}))
        raise RecordingError(
            f"{args.file}: no kinbot messages to replay: every channel is "
            f"encoded as {what}, not {ENCODING}"
        )
    checker = Checker()
    checker.prepare([remap(c["key"], rules) for c in s["channels"]])
    bus = bus_from_args(args)
    try:
        n = replay(
            bus,
            args.file,
            stop,
            args.rate,
            args.loop,
            args.start,
            args.keys,
            rules,
            checker=checker,
            publish_invalid=args.publish_invalid,
        )
    finally:
        bus.close()
    if line := checker.summary(args.publish_invalid):
        print(line, file=sys.stderr)
    print(f"replayed {n} messages", file=sys.stderr)
    return 0


def _interrupted(*_: object) -> None:
    raise KeyboardInterrupt


def _cmd_recover(args: argparse.Namespace) -> int:
    signal.signal(signal.SIGTERM, _interrupted)  # unwind: the temporary file is removed
    try:
        r = recover(args.broken, args.out)
    except KeyboardInterrupt:
        print(f"recover stopped: {args.out} not written", file=sys.stderr)
        return 130
    print(
        f"recovered {r['messages']} messages on {r['channels']} channels into {args.out} "
        f"({r['note']})"
    )
    return 0


def _cmd_export(args: argparse.Namespace, rest: list[str]) -> int:
    """The conversion lives with the Foxglove bridge (a service imports no other service):
    run its command, with every option after OUT passed on."""
    if not args.foxglove:
        raise ValueError("export needs a format: --foxglove (the only one)")
    cmd = [sys.executable, "-m", "services.foxglove_bridge", "export", str(args.inp), str(args.out)]
    return subprocess.call([*cmd, *rest])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m services.recorder", description="MCAP record/replay"
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="record a key expression to MCAP")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--keys", help="key expression (default kinbot/**)")
    service.add_service_args(r)
    r.set_defaults(fn=_cmd_record)
    i = sub.add_parser("info", help="channels, schemas, counts, rates, duration")
    i.add_argument("file", type=Path)
    i.add_argument("--json", action="store_true")
    i.add_argument(
        "--verify",
        action="store_true",
        help="read every chunk and check its CRC (default: trust a finished file's summary)",
    )
    i.set_defaults(fn=_cmd_info)
    rp = sub.add_parser("replay", help="publish a recording with its original timing")
    rp.add_argument("file", type=Path)
    rp.add_argument("--rate", type=float, default=1.0)
    rp.add_argument("--loop", action="store_true")
    rp.add_argument("--start", type=float, default=0.0, metavar="SECONDS")
    rp.add_argument("--keys", default=None)
    rp.add_argument("--remap", action="append", default=[], metavar="OLD=NEW")
    rp.add_argument(
        "--publish-invalid",
        action="store_true",
        help="also publish payloads that do not match the current schema of their key",
    )
    add_bus_args(rp)
    rp.set_defaults(fn=_cmd_replay)
    rc = sub.add_parser("recover", help="turn a file whose writer died into a valid one")
    rc.add_argument("broken", type=Path)
    rc.add_argument("out", type=Path)
    rc.set_defaults(fn=_cmd_recover)
    ex = sub.add_parser(
        "export",
        help="a copy with Foxglove schemas (python -m services.foxglove_bridge export; "
        "its options, e.g. --keep-msgpack --map MAP.yaml, are passed on)",
    )
    ex.add_argument("--foxglove", action="store_true", help="Foxglove schemas (protobuf)")
    ex.add_argument("inp", type=Path, metavar="IN")
    ex.add_argument("out", type=Path, metavar="OUT")
    ex.set_defaults(fn=None)
    args, rest = p.parse_known_args(argv)
    if args.cmd == "export":
        try:
            return _cmd_export(args, rest)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    if rest:
        p.error(f"unrecognized arguments: {' '.join(rest)}")
    try:
        return int(args.fn(args))
    except (RecordingError, KinbotError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
