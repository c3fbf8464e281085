"""The torque–speed saturation figures: samples at the region's edges are counted where they are."""

import numpy as np

from hound_deploy.robot import KIND_MASKS
from sim2sim.models import MotorRegion
from sim2sim.saturation import at_limits, plot_saturation, saturation_figures


def test_samples_at_each_edge_count_for_their_kind_only(tmp_path):
    region = MotorRegion()
    n = 200
    omega, tau = np.zeros((n, 12)), np.zeros((n, 12))
    hip, knee = KIND_MASKS["hip"], KIND_MASKS["knee"]
    no_load_hip = region.v_bus * region.k_v[1]
    omega[:, hip] = 0.8 * no_load_hip  # fast hips, at the back-EMF edge half of the time
    hi = region.bounds(omega)[1]
    tau[: n // 2, hip] = hi[: n // 2, hip]
    tau[:, knee] = np.where(np.arange(n)[:, None] % 4 == 0, -region.tau_peak[2], 10.0)  # a quarter at -τ_peak
    f = saturation_figures(tau, omega, region)
    assert f["hip"]["voltage_limit_share"] == 0.5 and f["hip"]["current_limit_share"] == 0.0
    assert f["knee"]["current_limit_share"] == 0.25 and f["knee"]["voltage_limit_share"] == 0.0
    assert f["roll"]["current_limit_share"] == f["roll"]["voltage_limit_share"] == 0.0
    np.testing.assert_allclose(f["hip"]["speed_use"], 0.8)
    np.testing.assert_allclose(f["knee"]["torque_use"], 1.0)
    assert f["roll"]["speed_use"] == 0.0 and f["hip"]["no_load_speed"] == no_load_hip
    # the drivers' torque range is a current limit too
    current, _ = at_limits(tau, omega, region, (np.full(12, -5.0), np.full(12, 5.0)))
    assert current[:, knee].all()
    plot_saturation({"fast": (tau, omega)}, region, tmp_path / "motors.png", title="synthetic")
    assert (tmp_path / "motors.png").stat().st_size > 10_000


def test_no_samples_is_said_not_divided_by():
    import pytest

    with pytest.raises(ValueError, match="at least one sample"):
        saturation_figures(np.zeros((0, 12)), np.zeros((0, 12)), MotorRegion())
