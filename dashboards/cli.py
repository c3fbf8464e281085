"""``hound-dashboard``: replay a run log in the browser dashboard, or export its contact figure.

    hound-dashboard --log run.mcap                      # http://127.0.0.1:8081, time slider, speed
    hound-dashboard --log run.mcap --export-png fig.png # paper-style contact / pitch figure, no server
    hound-dashboard --log trot.mcap --compare tripod.mcap --layout velocity --export-png fig.png
                                                        # two logs side by side, contacts + x-velocity

The live dashboard is started by ``hound-deploy`` itself (see its --dashboard-* options).
Exit status: 0 clean, 2 bad input (unreadable / foreign / truncated log, busy port).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading

from pathlib import Path

from dashboards.live import REPLAY_PORT
from dashboards.rows import FIGURE_LAYOUTS


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hound-dashboard", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--log", required=True, metavar="RUN.mcap", help="run log written by hound-deploy --log")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default %(default)s)")
    p.add_argument("--port", type=int, default=REPLAY_PORT,
                   help="port (default %(default)s, beside a live run's 8080)")
    p.add_argument("--export-png", metavar="OUT.png", help="write the contact / pitch figure and exit")
    p.add_argument("--range", metavar="START:END", help="with --export-png: seconds from the log's start")
    p.add_argument("--compare", metavar="OTHER.mcap", action="append", default=[],
                   help="with --export-png: another log drawn beside the first (repeatable)")
    p.add_argument("--layout", choices=FIGURE_LAYOUTS, default="pitch",
                   help="with --export-png: contacts above pitch (default) or above the x-velocity")
    p.add_argument("--gait-bound", type=float, default=None,
                   help="gait bound d of the stance window (default: from the logged policy's manifest)")
    return p


def _fail(msg: str) -> int:
    print(f"hound-dashboard: {msg}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    from hound_deploy.runlog import LogError, read_log

    if (args.compare or args.layout != "pitch") and not args.export_png:
        return _fail("--compare and --layout go with --export-png")
    from dashboards.replay import Replay, gait_bound_of, log_rows

    logs = []
    for path in [args.log, *args.compare]:
        try:
            logs.append(read_log(path))
        except LogError as e:
            return _fail(str(e))
        if not len(log_rows(logs[-1])["t"]):
            return _fail(f"{path}: the log has no telemetry rows")
    log = logs[0]
    bound, source = gait_bound_of(log, args.gait_bound)
    if args.export_png:
        from dashboards.figures import FigureRun, paper_figure
        from dashboards.replay import logged_gait, logged_orientation
        from hound_deploy.runlog import event_type

        t_range = None
        if args.range:
            try:
                a, b = (float(v) for v in args.range.split(":"))
            except ValueError:
                return _fail(f"--range {args.range!r}: expected START:END in seconds")
            length = min(float(t[-1] - t[0]) for t in (log_rows(lg)["t"][:, 0] for lg in logs))
            if not (math.isfinite(a) and math.isfinite(b) and a < b):
                return _fail(f"--range {args.range!r}: START must be before END")
            if a > length or b < 0:
                return _fail(f"--range {args.range!r}: the log{'s span' if len(logs) > 1 else ' spans'} 0 to "
                             f"{length:.1f} s")
            t_range = (a, b)
        runs = [FigureRun(log_rows(lg), gait_bound_of(lg, args.gait_bound)[0], logged_gait(lg)[0],
                          tuple(e["tick"] for e in lg.get("events") or [] if event_type(e) == "fault"),
                          Path(path).name if len(logs) > 1 else "", logged_orientation(lg))
                for lg, path in zip(logs, [args.log, *args.compare])]
        out = paper_figure(runs, args.export_png, layout=args.layout, t_range=t_range)
        print(f"hound-dashboard: wrote {out} ({len(runs)} log{'s' if len(runs) > 1 else ''}, {args.layout} layout, "
              f"gait bound {bound:g}, {source})")
        return 0

    from dashboards.live import DashboardError, exposure_warning
    from dashboards.live_view import open_server, stop_server

    try:
        server = open_server(args.host, args.port, "HOUND replay", port_flag="--port")
    except DashboardError as e:
        return _fail(str(e))
    if (warning := exposure_warning(args.host, False)) is not None:
        print(f"hound-dashboard: warning: {warning}", file=sys.stderr)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    replay = Replay(server, log, bound).start()
    print(f"hound-dashboard: replaying {args.log} ({replay.duration:.1f} s, gait bound {bound:g}, {source}) "
          f"at http://{args.host}:{server.get_port()}; Ctrl-C to stop", flush=True)
    try:
        while not done.wait(0.5):
            pass
    finally:
        replay.stop()
        stop_server(server)
    return 0
