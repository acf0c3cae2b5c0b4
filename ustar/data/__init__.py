"""ustar.data: datasets on disk, windows, normalisation, the DataModule, PX4 conversion.

``ustar.data.from_frames(frames, root=...)`` writes your own DataFrames as a dataset
(`ustar.data.own`); it is imported on first use, so ``import ustar.data.episodes`` stays light.
"""

from typing import Any

__all__ = ["from_frames"]


def __getattr__(name: str) -> Any:
    if name == "from_frames":
        from ustar.data.own import from_frames

        return from_frames
    raise AttributeError(f"module 'ustar.data' has no attribute {name!r}")
