"""``hound-dashboard``: replay a run log in the browser dashboard, or export its contact figure.

    hound-dashboard --log run.mcap                      # http://127.0.0.1:8081, time slider, speed
    hound-dashboard --log run.mcap --export-png fig.png # paper-style contact / pitch figure, no server

The live dashboard is started by ``hound-deploy`` itself (see its --dashboard-* options).
Exit status: 0 clean, 2 bad input (unreadable / foreign / truncated log, busy port).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading

from dashboards.live import REPLAY_PORT


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hound-dashboard", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--log", required=True, metavar="RUN.mcap", help="run log written by hound-deploy --log")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default %(default)s)")
    p.add_argument("--port", type=int, default=REPLAY_PORT,
                   help="port (default %(default)s, beside a live run's 8080)")
    p.add_argument("--export-png", metavar="OUT.png", help="write the contact / pitch figure and exit")
    p.add_argument("--range", metavar="START:END", help="with --export-png: seconds from the log's start")
    p.add_argument("--gait-bound", type=float, default=None,
                   help="gait bound d of the stance window (default: from the logged policy's manifest)")
    return p


def _fail(msg: str) -> int:
    print(f"hound-dashboard: {msg}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    from hound_deploy.runlog import LogError, read_log

    try:
        log = read_log(args.log)
    except LogError as e:
        return _fail(str(e))
    from dashboards.replay import Replay, gait_bound_of, log_rows

    if not len(log_rows(log)["t"]):
        return _fail(f"{args.log}: the log has no telemetry rows")
    bound, source = gait_bound_of(log, args.gait_bound)
    if args.export_png:
        from dashboards.figures import contact_pitch_figure

        t_range = None
        if args.range:
            try:
                a, b = (float(v) for v in args.range.split(":"))
            except ValueError:
                return _fail(f"--range {args.range!r}: expected START:END in seconds")
            t = log_rows(log)["t"][:, 0]
            length = float(t[-1] - t[0])
            if not (math.isfinite(a) and math.isfinite(b) and a < b):
                return _fail(f"--range {args.range!r}: START must be before END")
            if a > length or b < 0:
                return _fail(f"--range {args.range!r}: the log spans 0 to {length:.1f} s")
            t_range = (a, b)
        out = contact_pitch_figure(log_rows(log), bound, args.export_png, t_range=t_range)
        print(f"hound-dashboard: wrote {out} (gait bound {bound:g}, {source})")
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
