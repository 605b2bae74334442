"""The ``stagelab`` command line: ``simulate``, ``linearize``, ``identify``, ``sweep``, ``reproduce`` and
``serve``.

``simulate``, ``linearize``, ``identify`` and ``sweep`` read JSON from a file or ``-`` (stdin) and print JSON
(``sweep``: one object a line); bad input prints ``error: <field>: <message>`` on stderr and exits with
status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

SERVICE_NICE = -10
"""The nice value ``serve`` asks for where it may: about 9x a default process's CPU share."""


def _read_json(source: str) -> Any:
    text = sys.stdin.read() if source == "-" else Path(source).read_text()
    return json.loads(text)


def _read_input(source: str) -> tuple[bool, Any]:
    """``(True, data)``, or ``(False, None)`` after printing the input error."""
    try:
        return True, _read_json(source)
    except (OSError, json.JSONDecodeError) as e:
        print(f"error: input: cannot read JSON from {source!r}: {e}", file=sys.stderr)
        return False, None


def _json_verb(run: Callable[[Any], dict[str, Any]], source: str) -> int:
    from simulation.catalog import ScenarioError

    ok, data = _read_input(source)
    if not ok:
        return 2
    try:
        out = run(data)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    json.dump(out, sys.stdout, allow_nan=False)
    sys.stdout.write("\n")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from simulation.scenario import run_scenario

    return _json_verb(run_scenario, args.file)


def _linearize(args: argparse.Namespace) -> int:
    from simulation.axis_analysis import linearize_request

    return _json_verb(linearize_request, args.file)


def _identify(args: argparse.Namespace) -> int:
    from simulation.identify.request import identify

    return _json_verb(identify, args.file)


class _Progress:
    """A progress bar on stderr, redrawn in place (only when stderr is a terminal)."""

    def __init__(self) -> None:
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        width = 40
        filled = width * done // max(total, 1)
        sys.stderr.write(f"\rsweep [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
        sys.stderr.flush()
        self.shown = True

    def end(self) -> None:
        if self.shown:
            sys.stderr.write("\n")


def _sweep(args: argparse.Namespace) -> int:
    from backend.settings import Settings
    from simulation.catalog import ScenarioError
    from simulation.sweep import FORMATS, dump_row, iter_sweep, open_executor, parse_spec, write_table

    out = Path(args.out) if args.out else None
    if out is not None and out.suffix.lower() not in FORMATS:
        print(
            f"error: --out: unknown table format {out.suffix!r}; known: {', '.join(FORMATS)}", file=sys.stderr
        )
        return 2
    ok, data = _read_input(args.file)
    if not ok:
        return 2
    overrides = {
        k: getattr(args, k) for k in ("executor", "scheduler", "workers") if getattr(args, k) is not None
    }
    if args.scheduler is not None and args.executor is None:
        overrides["executor"] = "dask"
    try:
        spec = parse_spec({**data, **overrides} if isinstance(data, dict) else data)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    scheduler = spec.scheduler or (Settings().dask_scheduler if spec.executor == "dask" else None)
    try:
        executor = open_executor(spec.executor, scheduler, spec.workers)
    except (OSError, TimeoutError) as e:
        print(f"error: scheduler: cannot connect to {scheduler!r}: {e}", file=sys.stderr)
        return 2
    # Ctrl-C cancels: the chunks running finish, the rows computed are printed or written
    interrupted = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    progress = _Progress() if sys.stderr.isatty() else None
    try:
        with executor:
            rows = iter_sweep(spec, executor, cancelled=interrupted.is_set, progress=progress)
            if out is None:
                try:
                    for row in rows:
                        sys.stdout.write(dump_row(row) + "\n")
                        sys.stdout.flush()
                except BrokenPipeError:  # the reader left (`| head`): stop quietly
                    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            else:
                write_table(rows, spec.paths, spec.metrics, out)
    finally:
        signal.signal(signal.SIGINT, previous)
        if progress is not None:
            progress.end()
    return 130 if interrupted.is_set() else 0


def _reproduce(args: argparse.Namespace) -> int:
    try:
        from reproduce import write_report
    except ModuleNotFoundError as e:
        if (e.name or "").partition(".")[0] != "matplotlib":
            raise
        print(
            "error: reproduce: the report's figures need matplotlib: pip install 'stagelab[report]'",
            file=sys.stderr,
        )
        return 2

    path = write_report(Path(args.out), quick=args.quick)
    print(f"report written to {path}")
    return 0


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from backend.app import create_app
    from backend.rigs.config import ConfigError
    from backend.rigs.pacing import SWITCH_INTERVAL
    from backend.settings import Settings

    overrides: dict[str, Any] = {"host": args.host, "port": args.port}
    if args.config:
        overrides["config"] = Path(args.config)
    if args.forwarded_allow_ips is not None:
        overrides["forwarded_allow_ips"] = [
            ip.strip() for ip in args.forwarded_allow_ips.split(",") if ip.strip()
        ]
    settings = Settings(**{k: v for k, v in overrides.items() if v is not None})
    try:
        app = create_app(settings)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    # a small kernel send buffer, inherited by every accepted socket, makes a stalled stream client
    # reach its own drop-oldest queue within about a second instead of after megabytes of stale frames
    sock = socket.socket(socket.AF_INET6 if ":" in settings.host else socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, settings.stream_send_buffer)
    try:
        sock.bind((settings.host, settings.port))
    except OSError as e:
        print(f"error: port: cannot listen on {settings.host}:{settings.port}: {e.strerror}", file=sys.stderr)
        return 2
    sock.listen(256)
    print(f"stagelab: serving on http://{settings.host}:{sock.getsockname()[1]}", file=sys.stderr, flush=True)
    # the rigs' reader threads (the loops themselves with STAGELAB_LOOP_PROCESS=false) share the
    # interpreter with the event loop: one that wants it gets it within SWITCH_INTERVAL
    sys.setswitchinterval(SWITCH_INTERVAL)
    # the event loop holds the interpreter the loop threads need: a busy neighbour process must not
    # preempt it for long (threads started from here on inherit it; needs root or CAP_SYS_NICE)
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, SERVICE_NICE)
    config = uvicorn.Config(
        app,
        ws_per_message_deflate=False,
        log_level="warning",
        lifespan="on",
        # X-Forwarded-For would otherwise be believed from 127.0.0.1 (uvicorn's default), so any local
        # program could write another address into the audit log
        proxy_headers=bool(settings.forwarded_allow_ips),
        forwarded_allow_ips=settings.forwarded_allow_ips or None,
    )
    uvicorn.Server(config).run(sockets=[sock])
    return 0


def _emulate_target(args: argparse.Namespace) -> int:
    from hardware.link.emulator import serve

    return serve(args.rig, args.tcp, args.pty, args.host_timeout, args.loop_margin, args.duration)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``stagelab`` console script."""
    # before numpy loads: OpenBLAS threads turn the tiny matrix exponentials of a controller switch into
    # milliseconds when the other core is busy with a loop (benchmarks/README.md measures it)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser = argparse.ArgumentParser(
        prog="stagelab", description="Lab console for precision positioning stages"
    )
    verbs = parser.add_subparsers(dest="verb", required=True)
    sim = verbs.add_parser("simulate", help="run a scenario (JSON) and print the result (JSON)")
    sim.add_argument("file", help="scenario file, or - for stdin")
    sim.set_defaults(func=_simulate)
    lin = verbs.add_parser(
        "linearize", help="linear analysis of plant + controller, hybrid_xy per axis (JSON in, JSON out)"
    )
    lin.add_argument("file", help="request file, or - for stdin")
    lin.set_defaults(func=_linearize)
    ident = verbs.add_parser(
        "identify",
        help="excite a simulated loop, estimate its frequency responses, fit a model (JSON in/out)",
    )
    ident.add_argument("file", help="request file, or - for stdin")
    ident.set_defaults(func=_identify)
    swp = verbs.add_parser(
        "sweep", help="run a sweep (JSON, docs/sweeps.md); one JSON row a line, or a table file (--out)"
    )
    swp.add_argument("file", help="sweep file, or - for stdin")
    swp.add_argument("--out", default=None, help="write the table to FILE.parquet, FILE.csv or FILE.jsonl")
    swp.add_argument("--executor", choices=["local", "dask"], default=None, help="overrides the file's")
    swp.add_argument(
        "--scheduler",
        default=None,
        help="Dask scheduler address, e.g. tcp://host:8786 (default: the file's, else "
        "STAGELAB_DASK_SCHEDULER, else a LocalCluster)",
    )
    swp.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    swp.set_defaults(func=_sweep)
    rep = verbs.add_parser("reproduce", help="rerun the thesis's simulation results into a report")
    rep.add_argument("--out", default="reports/thesis", help="output folder (default: reports/thesis)")
    rep.add_argument("--quick", action="store_true", help="fewer sweep points, for a fast check")
    rep.set_defaults(func=_reproduce)
    srv = verbs.add_parser("serve", help="run the live rig service")
    srv.add_argument("--host", default=None, help="interface to bind (default 127.0.0.1)")
    srv.add_argument("--port", type=int, default=None, help="port (default 8000)")
    srv.add_argument(
        "--config", default=None, help="rig configuration TOML (default: the built-in simulated rigs)"
    )
    srv.add_argument(
        "--forwarded-allow-ips",
        default=None,
        help="comma-separated addresses of reverse proxies whose X-Forwarded-For is trusted "
        "(default: none; STAGELAB_FORWARDED_ALLOW_IPS)",
    )
    srv.set_defaults(func=_serve)
    emu = verbs.add_parser("emulate-target", help="run a real-time target emulator (docs/target-link.md)")
    emu.add_argument("--tcp", default=None, help="listen on HOST:PORT (port 0: any free port)")
    emu.add_argument("--pty", action="store_true", help="also (or only) serve on a new pty")
    emu.add_argument("--rig", default="thesis-piezo", help="built-in rig name or rig TOML path")
    emu.add_argument("--host-timeout", type=float, default=None, help="s without a host frame -> safe")
    emu.add_argument("--loop-margin", type=float, default=None, help="s a block may be late")
    emu.add_argument("--duration", type=float, default=None, help="exit after this many s")
    emu.set_defaults(func=_emulate_target)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
