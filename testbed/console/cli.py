"""`tfr-hil console`: the web ground-station console, live on a run's Zenoh bus or replaying its timeline.

    tfr-hil console --zenoh-connect tcp/127.0.0.1:PORT --out RUN_DIR   live (token in RUN_DIR/console.token)
    tfr-hil console --replay RUN_DIR                                    a finished run, with a scrub bar

Serves http://127.0.0.1:PORT/ (``--port``, default a free one) and prints the URL on
stderr. `tfr-hil run --console` starts one beside the run.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import socket
import stat
import sys
from pathlib import Path

TOKEN_FILE = "console.token"


class TokenError(ValueError):
    """The operator token file cannot be used (unreadable, or readable by others)."""


def write_token(path: Path) -> str:
    """A fresh random token (32 URL-safe characters) written to ``path`` with mode 0600."""
    tok = secrets.token_urlsafe(24)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(tok + "\n")
    os.chmod(path, 0o600)
    return tok


def read_token(path: Path) -> str:
    """The token in ``path``; refuses a file that group or others may read."""
    try:
        mode = path.stat().st_mode
        tok = path.read_text().strip()
    except OSError as e:
        raise TokenError(f"cannot read the console token file {path}: {e.strerror}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise TokenError(f"console token file {path} has mode {stat.S_IMODE(mode):04o}; it must be 0600")
    if len(tok) < 16:
        raise TokenError(f"console token file {path} holds no token (16 characters at least)")
    return tok


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--replay", type=Path, metavar="OUT_DIR", help="replay a finished run from OUT_DIR/timeline.jsonl")
    p.add_argument("--zenoh-connect", action="append", default=[], metavar="tcp/127.0.0.1:PORT",
                   help="live: the run's Zenoh endpoint (tfr-hil run prints it)")
    p.add_argument("--out", type=Path, default=None,
                   help="live: the run's output folder; the operator token is OUT/console.token (default runs/console)")
    p.add_argument("--new-token", action="store_true", help="live: write a fresh token even if one exists")
    p.add_argument("--port", type=int, default=0, help="HTTP port on 127.0.0.1 (default: a free one)")
    p.add_argument("--ready-file", type=Path, help="write {url, port, token_file, zenoh, pid} here once serving")


def add_parser(sub) -> None:
    p = sub.add_parser("console", help="web ground-station console (live on a run's bus, or --replay OUT_DIR)")
    add_arguments(p)
    p.set_defaults(func=lambda a: run_from_args(a))


def _bind(port: int) -> socket.socket:
    if not 0 <= port <= 65535:
        raise ValueError(f"--port must be 0..65535, got {port}")
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind(("127.0.0.1", port))
    except OSError as e:
        s.close()
        raise ValueError(f"--port {port}: cannot listen on 127.0.0.1:{port} ({e.strerror})") from None
    return s


def build_console(a):
    """(Console, token file or None) from parsed arguments; ValueError on bad input."""
    from protocol.bus import zenoh_config
    from testbed.console.feed import Feed, load_timeline
    from testbed.console.server import Console

    if a.replay is not None:
        if a.zenoh_connect or a.new_token:
            raise ValueError("--replay plays a finished run: give no --zenoh-connect / --new-token with it")
        tl = a.replay / "timeline.jsonl"
        if not tl.is_file():
            raise ValueError(f"--replay {a.replay}: no timeline.jsonl there (the output folder of a `tfr-hil run`)")
        return Console(Feed(load_timeline(tl)), None, title=f"replay of {a.replay}", replay=True), None
    if not a.zenoh_connect:
        raise ValueError("give --zenoh-connect tcp/127.0.0.1:PORT (the run's endpoint) or --replay OUT_DIR")
    zenoh_config(a.zenoh_connect)  # loopback-only check before anything is written
    out = a.out or Path("runs") / "console"
    tf = out / TOKEN_FILE
    token = write_token(tf) if (a.new_token or not tf.exists()) else read_token(tf)
    return Console(Feed(), token, a.zenoh_connect, title=f"live: {out}"), tf


def run_from_args(a) -> int:
    import uvicorn

    from testbed.console.server import create_app

    console, token_file = build_console(a)
    sock = _bind(a.port)
    port = sock.getsockname()[1]
    url = f"http://127.0.0.1:{port}/"

    def ready():
        msg = f"tfr-hil console: {url}"
        msg += f" (operator token in {token_file}, mode 0600)" if token_file else " (replay: read-only)"
        print(msg, file=sys.stderr, flush=True)
        if a.ready_file:
            tmp = a.ready_file.with_suffix(".tmp")
            tmp.write_text(json.dumps({"url": url, "port": port, "pid": os.getpid(), "zenoh": a.zenoh_connect,
                                       "token_file": str(token_file) if token_file else None}))
            tmp.replace(a.ready_file)

    console.on_ready = ready
    cfg = uvicorn.Config(create_app(console), log_level="warning", ws="websockets-sansio", lifespan="on",
                         timeout_graceful_shutdown=2)
    uvicorn.Server(cfg).run(sockets=[sock])
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tfr-hil console", description=__doc__.splitlines()[0])
    add_arguments(ap)
    try:
        return run_from_args(ap.parse_args(argv))
    except ValueError as e:
        print(f"tfr-hil console: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
