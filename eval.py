"""Evaluate runs: ``python eval.py run=RUN_DIR`` or ``python eval.py aggregate=DIR``.

A thin wrapper: the app is `ustar.cli.eval` (also the console script ``ustar-eval``).
"""

from ustar.cli.eval import main

if __name__ == "__main__":
    main()
