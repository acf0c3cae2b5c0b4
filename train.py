"""Train one variant: ``python train.py experiment=E5`` (see README and docs/training.md).

A thin wrapper: the app is `ustar.cli.train` (also the console script ``ustar-train``); this
checkout's conf/ is its config.
"""

from ustar.cli.train import main

if __name__ == "__main__":
    main()
