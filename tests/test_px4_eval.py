"""eval.py on real-flight data converted from PX4 logs (SPEC §5), with a tiny trained model."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from tests.conftest import CONF
from tests.px4_fixture import FIXTURE
from ustar.cli.eval import main_eval
from ustar.cli.px4 import arguments
from ustar.cli.train import run
from ustar.data.px4.convert import convert_dataset
from ustar.data.px4.fixtures import episode_topics, synthetic_episode, write_fixture


def test_frozen_model_on_converted_px4_logs(cfg, tmp_path: Path) -> None:
    with initialize_config_dir(version_base="1.3", config_dir=CONF):
        px4 = compose("px4", overrides=[f"input={tmp_path / 'logs'}",
                                        f"root={tmp_path / 'px4'}",
                                        "min_segment_s=5"])
    (tmp_path / "logs").mkdir()
    for i, seconds in enumerate((12.0, 9.0)):  # two logs of different length
        ep = synthetic_episode(FIXTURE["synthetic"], seconds, px4.rate_hz, episode_id=i)
        write_fixture(tmp_path / "logs" / f"flight{i}.ulg",
                      episode_topics(ep, FIXTURE, px4.mapping))
    manifest = convert_dataset(**arguments(px4))
    assert len(manifest["episodes"]) == 2

    train = cfg("experiment=E3", f"paths.output_dir={tmp_path / 'run'}")
    run(train)
    stats_before = torch.load(tmp_path / "run/checkpoints/best.ckpt",
                              weights_only=True)["state_dict"]["net.norm.state_std"]
    with initialize_config_dir(version_base="1.3", config_dir=CONF):
        ev = compose("eval", overrides=[f"run={tmp_path / 'run'}", "data=px4",
                                        f"data.root={tmp_path / 'px4'}",
                                        "evaluation.cost.repeats=2",
                                        "paths.output_dir=unused"])
    metrics = main_eval(ev)
    saved = json.loads((tmp_path / "run/eval_px4/metrics.json").read_text())
    assert saved["px4/one_step_rmse"] == metrics["px4/one_step_rmse"] > 0
    for key in ("rmse_velocity_mps", "rmse_rates_radps", "rmse_attitude_rad",
                "rmse_position_m", "rollout_pos_rmse_m", "rollout_rmse@0.5s",
                "diverged_episodes", "deriv_rmse_velocity"):
        assert f"px4/{key}" in saved
    assert "px4/rollout_pos_rmse_m_jsb" not in saved  # no simulator reference on real flights
    # normalisation comes from the checkpoint, untouched by the real data
    stats_after = torch.load(tmp_path / "run/checkpoints/best.ckpt",
                             weights_only=True)["state_dict"]["net.norm.state_std"]
    torch.testing.assert_close(stats_before, stats_after)
    horizons = (tmp_path / "run/eval_px4/horizons.csv").read_text().splitlines()
    # unequal episode lengths (12 s, 9 s): the horizon table runs to the longer rollout
    assert len(horizons) - 1 == round(12.0 / 0.02) + 1 - 50
