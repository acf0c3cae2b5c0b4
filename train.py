"""Train one variant: ``python train.py experiment=E5`` (see README and docs/training.md)."""

import sys

import hydra
from omegaconf import DictConfig

from ustar.cli.train import ConfigError, run


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the test one-step RMSE (for sweepers)."""
    try:
        return float(run(cfg).get("test/one_step_rmse", float("nan")))
    except ConfigError as err:  # a config problem: say what and how to fix, no traceback
        print(f"config error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
