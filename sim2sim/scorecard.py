"""The scorecard: a small battery of every scenario, gates, and one HTML report.

Treadmill, push, velocity tracking and steps, each ideal and faithful, at sizes that finish in a
few minutes on two cores (``ScorecardConfig``; the tracking battery's commands cut to the bundle's
trained ranges, ``CommandRanges.within``); ``out/`` receives each scenario's JSON and PNGs,
``scorecard.json`` (reports + gate verdicts) and ``index.html``. With more than one worker the
scenarios share one started pool (``Runner.started``) and run at once: the lockstep treadmill as a
task of its own, one process more, and push, track and steps each on a thread of this process that
submits its batched runs to the pool and draws its figures (``plotting``) when they are back, so
the pool has work queued until the last run.
"""

from __future__ import annotations

import dataclasses
import html
import json
import subprocess
import time
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hound_deploy.bundle import read_manifest
from sim2sim import push, steps, track, treadmill
from sim2sim.episode import load_bundle
from sim2sim.gates import Gates, check
from sim2sim.sweep import Runner
from sim2sim.terrain import Scene


@dataclass(frozen=True)
class ScorecardConfig:
    treadmill_speeds: tuple[float, ...] = (0.0, 0.5)  # m/s
    treadmill_segment: float = 6.0  # s per speed
    push_impulses: tuple[float, ...] = (20.0, 40.0, 60.0)  # N·s
    push_directions: tuple[float, ...] = (0.0, 90.0, 180.0, 270.0)  # deg
    push_phases: tuple[float, ...] = (0.0,)
    track: track.TrackConfig = field(default_factory=lambda: track.TrackConfig(episodes=16, duration=8.0))
    steps: steps.StepsConfig = field(default_factory=lambda: steps.StepsConfig(
        heights=(0.03, 0.06, 0.10, 0.15), speeds=(0.5, 1.0), trials=3))


def run(policy: str, out: Path, gates: Gates, config: ScorecardConfig = ScorecardConfig(),
        runner: Runner = Runner(), seed: int = 0, fidelity_file: str | Path | None = None) -> dict:
    """Every scenario, the gates, JSON + PNGs + ``index.html`` under ``out``; ``fidelity_file``:
    the faithful robot's actuator figures (``hound-eval sysid``'s), if not the robot file's."""
    from sim2sim.actuator_params import load_params

    params = load_params(fidelity_file) if fidelity_file else None
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    manifest = read_manifest(policy)
    trained = manifest.training
    tread = {"policy": policy, "speeds": list(config.treadmill_speeds), "segment": config.treadmill_segment,
             "out": out, "seed": seed, "params": params}
    scenarios = {  # the longest first: the pool's queue ends on short runs
        "steps": lambda r: steps.evaluate(policy, config.steps, out, seed, runner=r, params=params),
        "track": lambda r: track.evaluate(policy, dataclasses.replace(config.track, ranges=config.track.ranges.within(
            trained.command_ranges if trained else None)), out, Scene(), seed, r, params),
        "push": lambda r: push.evaluate(policy, config.push_impulses, config.push_directions, config.push_phases, out,
                                        r, params),
    }
    load_bundle(policy)  # here first: its ONNX twin cached before the pool's processes load it (``onnx_cache``)
    bar = tqdm(total=1 + len(scenarios), desc="scorecard", unit="scenario", disable=None)
    with bar, runner.started(extra=1) as r, ThreadPoolExecutor(len(scenarios) if r.pool else 1) as threads:
        beside = r.pool if r.pool is not None else threads  # the lockstep treadmill: one process more on the pool
        jobs: dict[Future, str] = {beside.submit(_timed, treadmill.evaluate, **tread): "treadmill"}
        jobs |= {threads.submit(_timed, scenario, r): name for name, scenario in scenarios.items()}
        done, wall = {}, {}
        for job in as_completed(jobs):
            name = jobs[job]
            done[name], wall[name] = job.result()
            bar.set_postfix_str(f"{name} done")
            bar.update()
    reports = {name: done[name] for name in ("treadmill", "push", "track", "steps")}
    for name, rep in reports.items():
        (out / f"{name}.json").write_text(json.dumps(rep, indent=2))
    verdicts = check(gates, measures(reports))
    card = {"policy": policy, "fidelity_file": None if fidelity_file is None else str(fidelity_file), "provenance": manifest.provenance, "git_commit": _git_commit(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "wall_s": time.perf_counter() - started,
            "scenario_wall_s": wall,
            "passed": all(v["passed"] for v in verdicts), "gates": verdicts, "reports": reports}
    (out / "scorecard.json").write_text(json.dumps(card, indent=2))
    (out / "index.html").write_text(render(card))
    return card


def _timed(fn, *args, **kwargs) -> tuple[dict, float]:
    """``fn(*args, **kwargs)`` and its wall time [s] (module-level: a pool's task)."""
    t0 = time.perf_counter()
    return fn(*args, **kwargs), time.perf_counter() - t0


def measures(reports: dict) -> dict[str, float | None]:
    """The gated measures (faithful runs) from the scenario reports, keyed by gate name."""
    tm = reports["treadmill"]["runs"]["faithful"]["speeds"]
    rmse = [s.get("forward_speed", {}).get("rmse") for s in tm]
    mean_error = [abs(s["forward_speed"]["mean"] - s["speed"]) if "forward_speed" in s else None for s in tm]
    tilt = [s.get("tilt_deg", {}).get("max") for s in tm]
    lifted = reports["treadmill"].get("lifted_leg")
    down = [s["legs"][lifted]["contact_share"] if lifted and "legs" in s else None for s in tm]
    tr = reports["track"]["runs"]["faithful"]
    err = {k: (tr["error"][k] or {}).get("mean") for k in track.AXES}
    heights = [v["max_height"] or 0.0 for v in reports["steps"]["runs"]["faithful"]["per_speed"].values()]
    return {
        "treadmill_survival_min": float(np.mean([s["survived"] for s in tm])),
        "treadmill_speed_rmse_max": max(rmse) if rmse and None not in rmse else None,
        "push_survival_min": reports["push"]["runs"]["faithful"]["survival"],
        "track_survival_min": tr["survival"],
        "track_vx_error_max": err["vx"], "track_vy_error_max": err["vy"], "track_wz_error_max": err["wz"],
        "track_transfer_ratio_max": reports["track"]["transfer"]["error"]["vx"],
        "torque_limit_time_max": (tr["torque_limit_time"] or {}).get("mean"),
        "steps_max_height_min": max(heights) if heights else None,
        "treadmill_mean_speed_error_max": _worst(mean_error), "treadmill_tilt_max_deg": _worst(tilt),
        "lifted_leg_contact_max": _worst(down),
    }


def _worst(values: list) -> float | None:
    """The largest of per-speed values, None when any speed did not measure it (a fall)."""
    return max(values) if values and None not in values else None


def _git_commit() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                              cwd=Path(__file__).parent).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _fmt(x) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.3g}"
    return html.escape(str(x))


def _table(header: list[str], rows: list[list]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _summaries(reports: dict) -> dict[str, str]:
    """Per scenario an HTML table: ideal, faithful (and their ratio where one is defined)."""
    tm = reports["treadmill"]["runs"]
    rows = [[s["speed"], name, s["survived"], s.get("forward_speed", {}).get("rmse"),
             s.get("schedule_agreement")] for name in tm for s in tm[name]["speeds"]]
    out = {"treadmill": _table(["belt m/s", "fidelity", "survived", "speed RMSE m/s", "schedule agreement"], rows)}
    p = reports["push"]
    out["push"] = _table(["fidelity", "survival"], [[n, r["survival"]] for n, r in p["runs"].items()]
                         + [["faithful / ideal", p["transfer_ratio"]]])
    t = reports["track"]
    rows = [[n, r["survival"], *[(r["error"][k] or {}).get("mean") for k in track.AXES],
             (r["cost_of_transport"] or {}).get("mean"), (r["torque_limit_time"] or {}).get("mean"),
             (r["speed_limit_time"] or {}).get("mean")] for n, r in t["runs"].items()]
    tt = t["transfer"]
    rows.append(["faithful / ideal", tt["survival"], *[tt["error"][k] for k in track.AXES], tt["cost_of_transport"],
                 None, None])
    out["track"] = _table(["fidelity", "survival", "|e vx| m/s", "|e vy| m/s", "|e wz| rad/s", "CoT",
                           "time at torque limit", "time at speed limit"], rows)
    s = reports["steps"]
    rows = [[v, *(s["runs"][n]["per_speed"][v]["max_height"] for n in s["runs"]), s["transfer"]["max_height_ratio"][v]]
            for v in s["runs"]["ideal"]["per_speed"]]
    out["steps"] = _table(["speed m/s", *[f"Max-Height {n} m" for n in s["runs"]], "faithful / ideal"], rows)
    return out


PNGS = {"treadmill": ["treadmill_ideal.png", "treadmill_faithful.png"], "push": ["push_ideal.png", "push_faithful.png"],
        "track": ["track.png"], "steps": ["steps.png"]}


def render(card: dict) -> str:
    """``index.html``: verdict, gates table, each scenario's numbers and figures (relative PNG paths)."""
    verdict = "PASS" if card["passed"] else "FAIL"
    gates = "".join(
        f"<tr class='{'ok' if g['passed'] else 'bad'}'><td>{html.escape(g['gate'])}</td><td>{_fmt(g['value'])}</td>"
        f"<td>{'≥' if g['gate'].endswith('_min') else '≤'} {_fmt(g['threshold'])}</td>"
        f"<td>{'pass' if g['passed'] else 'FAIL'}</td></tr>" for g in card["gates"])
    sections = "".join(
        f"<h2>{name}</h2>{table}<div>" + "".join(f"<img src='{png}' alt='{png}'>" for png in PNGS[name]) + "</div>"
        for name, table in _summaries(card["reports"]).items())
    prov = html.escape(json.dumps(card["provenance"]))
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>Scorecard: {html.escape(Path(card['policy']).name)}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; max-width: 1100px; }}
table {{ border-collapse: collapse; margin: 0.5em 0 1em; }}
td, th {{ border: 1px solid #bbb; padding: 3px 8px; text-align: right; }}
th {{ background: #eee; }} td:first-child {{ text-align: left; }}
tr.ok td {{ background: #e3f6e3; }} tr.bad td {{ background: #fbe0e0; }}
.verdict {{ font-size: 1.4em; font-weight: bold; color: {'#1a7f1a' if card['passed'] else '#b00'}; }}
img {{ max-width: 100%; margin: 4px 0; }}
</style></head><body>
<h1>Scorecard: {html.escape(card['policy'])}</h1>
<p class="verdict">{verdict}: {sum(g['passed'] for g in card['gates'])} of {len(card['gates'])} gates pass</p>
<p>Created {html.escape(card['created'])} in {card['wall_s']:.0f} s, toolkit commit {_fmt(card['git_commit'])}.
Policy provenance: <code>{prov}</code>. Gated measures are the faithful runs' (every model on); ideal is
training-like. Raw numbers: <a href="scorecard.json">scorecard.json</a>.</p>
<h2>gates</h2>
<table><tr><th>gate</th><th>measured</th><th>threshold</th><th>verdict</th></tr>{gates}</table>
{sections}
</body></html>
"""
