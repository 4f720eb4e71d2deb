"""The study's numbers of a run (studies.run_metrics) on hand-worked histories, and the worn
shape the pre-worn cup is fitted to (studies.total_worn_geometry)."""

import numpy as np
import pytest
import xarray as xr

from hipwear.config import scenario_from_dict
from hipwear.model import build_model
from hipwear.studies import run_metrics, total_worn_geometry


def _history(rates, update_cycles=25_000, depth_at=(3, 5), shape=(8, 10)):
    """A run's dataset with the given total rates (m³/cycle) per update, cup and head wearing
    half each, and the cup's wear all in one cell."""
    rates = np.asarray(rates, float)
    n = len(rates)
    dc = np.full(n, float(update_cycles))
    total = np.cumsum(rates * dc)
    th = (np.arange(shape[0]) + 0.5) * np.pi / shape[0]
    ph = (np.arange(shape[1]) + 0.5) * np.pi / shape[1]
    cup = np.zeros((1, *shape))
    cup[0, depth_at[0], depth_at[1]] = 1e-6
    return xr.Dataset(
        {"cycles": ("update", np.cumsum(dc)), "update_cycles": ("update", dc),
         "total_rate": ("update", rates), "total_volume": ("update", total),
         "cup_volume": ("update", 0.6 * total), "head_volume": ("update", 0.4 * total),
         "cup_max_depth": ("update", np.linspace(1e-7, 1e-6, n)),
         "head_max_depth": ("update", np.linspace(1e-7, 8e-7, n)),
         "cup_depth": (("map_update", "theta", "phi"), cup)},
        coords={"theta": th, "phi": ph})


def test_run_metrics_on_a_hand_worked_two_stage_history():
    # eight updates: the last quarter (two) has mean 2; within 15 % of it (|r − 2| ≤ 0.3)
    # from the fifth update on (2.1), so the transition is the end of the fourth, 100 000
    rates = np.array([8.0, 6.0, 4.0, 3.0, 2.1, 2.05, 2.1, 1.9]) * 1e-17
    m = run_metrics(_history(rates), inclination_deg=45.0)
    assert m["running_in_rate"] == 8e-17
    assert m["steady_rate"] == pytest.approx(2e-17, rel=1e-15)
    assert m["transition_cycles"] == 100_000
    assert m["steady_window_change"] == pytest.approx((1.9 - 2.1) / 2.0, rel=1e-12)
    assert m["total_cycles"] == 200_000
    assert m["total_volume"] == pytest.approx(float(np.sum(rates)) * 25_000, rel=1e-12)
    assert m["cup_to_head_volume"] == pytest.approx(1.5, rel=1e-12)
    assert m["cup_max_depth"] == 1e-6 and m["head_max_depth"] == 8e-7
    # the wear-weighted centre of a single worn cell is that cell
    assert m["contact_theta_deg"] == pytest.approx(np.degrees(3.5 * np.pi / 8), rel=1e-12)
    assert m["contact_phi_deg"] == pytest.approx(np.degrees(5.5 * np.pi / 10), rel=1e-12)
    assert m["inclination_deg"] == 45.0


def test_a_rate_that_leaves_the_band_late_moves_the_transition():
    # an update outside the band after it was entered: the transition is after that one
    rates = np.array([8.0, 2.0, 2.0, 3.0, 2.0, 2.0, 2.0, 2.0]) * 1e-17
    assert run_metrics(_history(rates), 45.0)["transition_cycles"] == 100_000
    # steady from the first update on: no transition (0), and no change across the window
    flat = run_metrics(_history(np.full(8, 2e-17)), 45.0)
    assert flat["transition_cycles"] == 0.0 and flat["steady_window_change"] == 0.0


def test_the_worn_geometry_is_the_cup_s_wear_plus_the_head_s_seen_over_the_cycle():
    model = build_model(scenario_from_dict({"numerics": {"n_theta": 16, "n_phi": 16,
                                                         "steps_per_cycle": 8}}))
    rng = np.random.default_rng(2)
    w_cup = 1e-7 * rng.random(model.grid.shape)
    # no head wear: the cup's own; a uniform head wear adds itself everywhere (the head is
    # seen at every step through sampling weights that sum to one)
    np.testing.assert_array_equal(total_worn_geometry(model, w_cup, np.zeros(model.head.shape)),
                                  w_cup)
    np.testing.assert_allclose(total_worn_geometry(model, w_cup, np.full(model.head.shape, 4e-8)),
                               w_cup + 4e-8, rtol=1e-12, atol=0)
    # linear in the head wear, and each step's view counted once: the mean over the cycle
    w_head = 1e-7 * rng.random(model.head.shape)
    from hipwear.wear import CupSampler

    seen = CupSampler.build(model.grid, model.head, model.samples.rotation).seen(w_head)
    np.testing.assert_allclose(total_worn_geometry(model, 0 * w_cup, w_head),
                               seen.sum(axis=0) / model.samples.n_steps, rtol=1e-12)
