"""Train one variant: ``python train.py experiment=E5`` (see README and docs/training.md)."""

import sys

import hydra
from omegaconf import DictConfig

from ustar.cli.app import hydra_output_dir, user_errors
from ustar.cli.train import run


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float:
    """Hydra entry point; returns the test one-step RMSE (for sweepers).

    A config error leaves no run folder behind (Hydra's own files are removed with it).
    """
    out = hydra_output_dir()
    again = " ".join(a for a in sys.argv[1:] if not a.startswith("ckpt_path="))
    with user_errors(f"`python train.py {again} ckpt_path={out}` resumes from the last "
                     "finished epoch", discard=out):
        return float(run(cfg).get("test/one_step_rmse", float("nan")))


if __name__ == "__main__":
    main()
