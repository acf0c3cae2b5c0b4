"""Evaluate runs: ``python eval.py run=RUN_DIR`` or ``python eval.py aggregate=DIR``."""

import hydra
from omegaconf import DictConfig

from ustar.cli.app import user_errors
from ustar.cli.eval import main_eval


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> None:
    """Hydra entry point (see conf/eval.yaml)."""
    with user_errors("rerun the same command (every file is written atomically)"):
        main_eval(cfg)


if __name__ == "__main__":
    main()
