"""ustar: physics-informed, uncertainty-aware learning of fixed-wing UAV flight dynamics.

The Python API (docs/api.md): ``ustar.load_run(folder)`` gives a trained `ustar.api.Model`
(``predict``, ``simulate``, ``step``); ``ustar.load_dataset(root)`` gives episodes as
DataFrames. Both are imported on first use, so ``import ustar.frames`` stays torch-free.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

__all__ = ["__version__", "load_dataset", "load_run"]


def __getattr__(name: str) -> Any:
    if name in ("load_run", "load_dataset"):
        from ustar import api

        return getattr(api, name)
    raise AttributeError(f"module 'ustar' has no attribute {name!r}")
