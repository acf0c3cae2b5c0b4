"""Multi-start rollouts (issue 15 §2).

The starts grid, zero error for an oracle, pooling over starts, the per-episode rows and the
Euclidean position keys.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.test_evaluate import Oracle, episodes, settings  # noqa: F401 (fixtures)
from ustar.eval.evaluate import evaluate_subset
from ustar.eval.multistart import (
    Start,
    multistart_metrics,
    position_norms,
    rollout_starts,
    subset_starts,
)


def short_settings(base: dict) -> dict:
    """Tiny episodes are 4 s (H = 50 of 201 samples): starts every 0.5 s, rolled 1 s."""
    return {**base, "multi_start": {**base["multi_start"], "start_every_s": 0.5,
                                    "horizon_s": 1.0}, "horizons_s": [0.5, 1]}


def test_starts_grid_and_the_oracle_gives_zero_error(episodes, settings) -> None:  # noqa: F811
    eps = episodes["test"]
    s = short_settings(settings)
    starts = subset_starts(eps, 50, 0.02, s)
    # 151 predictable samples, 50 rolled: starts at 50, 75, ..., 150 -> 5 per episode
    assert [st.index for st in starts if st.episode == 0] == [50, 75, 100, 125, 150]
    assert all(st.steps == 50 for st in starts)
    result = evaluate_subset(Oracle(eps, 0.02), "test", eps, 50, s)
    m = result.metrics
    assert m["test/ms_starts"] == 5 * len(eps)
    assert m["test/ms_diverged_starts"] == 0
    for h in ("0.5s", "1s"):
        assert m[f"test/ms_rollout_rmse@{h}"] < 1e-5  # float32 rollout: zero up to rounding
        assert m[f"test/ms_rollout_err@{h}"] < 1e-5
        assert m[f"test/ms_rollout_starts@{h}"] == 5 * len(eps)
    assert m["test/ms_rollout_pos_euclid_max_m"] < 1e-3
    row = result.episodes[0].row
    assert row["ms_rollout_rmse@1s"] < 1e-5 and "ms_rollout_starts@1s" not in row
    # the whole-episode keys stay, the new position keys sit beside them
    assert {"test/rollout_pos_rmse_m", "test/rollout_pos_euclid_rms_m",
            "test/rollout_pos_euclid_max_m", "test/rollout_err@1s"} <= set(m)
    assert {"rollout_pos_euclid_rms_m", "rollout_err@1s", "rollout_rmse@0.5s"} <= set(row)


def test_disabled_multi_start_adds_no_keys(episodes, settings) -> None:  # noqa: F811
    eps = episodes["test"][:1]
    s = short_settings(settings)
    s["multi_start"]["enabled"] = False
    m = evaluate_subset(Oracle(eps, 0.02), "test", eps, 50, s).metrics
    assert not any("/ms_" in k for k in m)


def test_pooling_over_starts_and_divergence() -> None:
    """Known errors: start 0 off by 1 std in u at every step, start 1 exact, start 2 diverged.

    Start 2 diverges after 2 steps. The instantaneous error pools the starts alive at h.
    """
    std = np.ones(12)
    truth = np.zeros((3, 4, 12))
    pred = truth.copy()
    pred[0, :, 0] = 1.0
    pred[2, 2:] = np.nan
    starts = [Start(0, 5, 4), Start(0, 9, 4), Start(1, 5, 4)]
    m, per_ep = multistart_metrics("s/", pred, truth, starts, std, 1.0, [1, 4])
    # step 1: squares 1/12 (start 0), 0, 0 -> mean over starts and states 1/36
    assert m["s/ms_rollout_err@1s"] == pytest.approx(math.sqrt(1 / 36))
    # step 4: start 2 gone: mean of 1/12 and 0
    assert m["s/ms_rollout_err@4s"] == pytest.approx(math.sqrt(1 / 24))
    assert m["s/ms_rollout_starts@4s"] == 2 and m["s/ms_diverged_starts"] == 1
    assert per_ep[1]["ms_rollout_rmse@1s"] == 0.0
    assert per_ep[0]["ms_rollout_rmse@4s"] == pytest.approx(math.sqrt(1 / 24))


def test_euclidean_position_is_sqrt3_above_per_axis_rms() -> None:
    err = [np.full((10, 3), 2.0), np.full((10, 3), 1.0)]
    rms, peak = position_norms(err)
    per_axis = math.sqrt(np.mean(np.concatenate(err) ** 2))
    assert rms == pytest.approx(math.sqrt(3) * per_axis)
    assert peak == pytest.approx((math.sqrt(12) + math.sqrt(3)) / 2)  # mean of per-episode max


def test_short_episode_gets_one_start(episodes) -> None:  # noqa: F811
    eps = episodes["test"][:2]
    starts = rollout_starts(eps, 50, every=10, steps=500)
    assert starts == [Start(0, 50, 151), Start(1, 50, 151)]
