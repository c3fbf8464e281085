"""Gates from TOML and the scorecard report."""

import dataclasses
import json
import tomllib

import pytest

from sim2sim.gates import DEFAULTS, Gates, GatesError, check, policy_settings
from sim2sim.scorecard import ScorecardConfig, run
from sim2sim.steps import StepsConfig
from sim2sim.sweep import Runner
from sim2sim.track import TrackConfig


def test_defaults_are_the_shipped_file_and_a_user_file_overrides_them(tmp_path):
    shipped = tomllib.loads(DEFAULTS.read_text())["gates"]
    assert {k: v for k, v in dataclasses.asdict(Gates.load()).items() if v is not None} == shipped
    user = tmp_path / "gates.toml"
    user.write_text("[gates]\npush_survival_min = 0.9\n")
    g = Gates.load(user)
    assert g.push_survival_min == 0.9 and g.track_vx_error_max == shipped["track_vx_error_max"]


@pytest.mark.parametrize("text", ["[gates]\npush_survival = 0.9\n", "[gates]\npush_survival_min = 'high'\n",
                                  "[gates]\npush_survival_min = true\n", "push_survival_min = 0.9\n", "[gates\n"])
def test_bad_gates_files(tmp_path, text):
    path = tmp_path / "gates.toml"
    path.write_text(text)
    with pytest.raises(GatesError):
        Gates.load(path)


def test_min_and_max_gates_and_missing_measures():
    rows = {r["gate"]: r for r in check(Gates.load(), {"push_survival_min": 0.5, "track_vx_error_max": 0.3,
                                                       "track_vy_error_max": 0.25})}
    assert rows["push_survival_min"]["passed"]  # at the threshold passes
    assert not rows["track_vx_error_max"]["passed"] and rows["track_vy_error_max"]["passed"]
    assert not rows["steps_max_height_min"]["passed"]  # not measured: fails


TINY = ScorecardConfig(treadmill_speeds=(0.0,), treadmill_segment=3.0, push_impulses=(10.0,),
                      push_directions=(0.0,), track=TrackConfig(episodes=2, duration=2.0),
                      steps=StepsConfig(heights=(0.05,), speeds=(1.0,), trials=1, time_factor=1.0))


def test_scorecard_writes_the_report(tmp_path):
    card = run("policies/stand.pt", tmp_path, Gates.load(), TINY, Runner(workers=1))
    verdict = {g["gate"]: g["passed"] for g in card["gates"]}
    assert verdict["push_survival_min"] and verdict["treadmill_survival_min"]  # it stands through a small push
    assert not verdict["track_vx_error_max"] and not verdict["steps_max_height_min"]  # but does not walk
    assert not card["passed"]
    page = (tmp_path / "index.html").read_text()
    assert "FAIL" in page and all(g in page for g in verdict)
    for png in ("treadmill_ideal.png", "treadmill_faithful.png", "push_ideal.png", "push_faithful.png",
                "track.png", "steps.png"):
        assert f"src='{png}'" in page and (tmp_path / png).stat().st_size > 5_000
    saved = json.loads((tmp_path / "scorecard.json").read_text())
    assert saved["gates"] == card["gates"] and set(saved["reports"]) == {"treadmill", "push", "track", "steps"}


def _assert_close(a, b, path=""):
    """Equal reports: numbers to 1e-9 (runs batched otherwise round otherwise), NaN equal to NaN."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _assert_close(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12, nan_ok=True), path
    else:
        assert a == b, path


def test_the_scenarios_at_once_on_a_pool_give_the_reports_of_one_after_another(tmp_path):
    """Two workers: the scenarios run at once (threads submitting to one started pool, their figures
    drawn one at a time); every report and figure is the one of the scenarios run in turn here (to
    rounding: two workers split each batch in two runs, one worker's runs hold the ideal and the
    faithful robots together)."""
    alone = run("policies/trot.pt", tmp_path / "alone", Gates.load(), TINY, Runner(workers=1, batch=8))
    pooled = run("policies/trot.pt", tmp_path / "pool", Gates.load(), TINY, Runner(workers=2, batch=8))
    _assert_close(pooled["reports"], alone["reports"])
    assert [g["passed"] for g in pooled["gates"]] == [g["passed"] for g in alone["gates"]]
    assert set(pooled["scenario_wall_s"]) == {"treadmill", "push", "track", "steps"}
    for png in sorted(p.name for p in (tmp_path / "alone").glob("*.png")):
        assert (tmp_path / "pool" / png).stat().st_size > 5_000


def test_a_shipped_policy_has_its_own_speeds_and_gates(tmp_path):
    """``[policy.NAME]`` of the shipped file (by bundle file name): the tripod's acceptance as gates
    over the defaults, its treadmill speeds; a gate no table sets is not checked; a user's file
    still has the last word."""
    g = Gates.load(policy="policies/tripod.pt")
    assert g.lifted_leg_contact_max == 0.02 and g.treadmill_speed_rmse_max == 0.15
    assert g.push_survival_min == Gates.load().push_survival_min and g.treadmill_tilt_max_deg is None
    assert policy_settings("some/where/tripod.pt") == {"treadmill_speeds": [0.3, 0.5], "treadmill_segment": 20.0}
    assert policy_settings("policies/mine.pt") == {} and Gates.load(policy="mine.pt") == Gates.load()
    assert Gates.load(policy="biped.pt").treadmill_tilt_max_deg == 20.0
    assert Gates.load(policy="gallop.pt").treadmill_mean_speed_error_max == 0.3
    rows = {r["gate"]: r for r in check(g, {"lifted_leg_contact_max": 0.05})}
    assert not rows["lifted_leg_contact_max"]["passed"] and "treadmill_tilt_max_deg" not in rows
    user = tmp_path / "gates.toml"
    user.write_text("[gates]\nlifted_leg_contact_max = 0.1\n")
    assert Gates.load(user, policy="tripod.pt").lifted_leg_contact_max == 0.1
    user.write_text("[gates]\npush_survival_min = 0.9\n[policy.tripod.gates]\npush_survival_min = 1\n")
    with pytest.raises(GatesError, match="expected one"):
        Gates.load(user)


def test_a_battery_asks_only_for_trained_commands():
    """The scorecard's tracking commands are cut to the bundle's trained ranges: a forward-only
    gallop is not asked to walk backwards (the deploy loop would clamp it and the error measure the
    clamp); an axis outside the battery's keeps the trained range; no record: unchanged."""
    from sim2sim.track import CommandRanges

    r = CommandRanges(vx=(-0.6, 1.2), vy=(-0.4, 0.4), wz=(-0.8, 0.8))
    cut = r.within({"vx": (0.0, 5.0), "vy": (-0.3, 0.3), "wz": (1.0, 2.0)})
    assert (cut.vx, cut.vy, cut.wz) == ((0.0, 1.2), (-0.3, 0.3), (1.0, 2.0))
    assert r.within(None) is r
