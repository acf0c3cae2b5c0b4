"""The one wrapper around Hydra instantiation: plain-dict specs in, objects out."""

from __future__ import annotations

from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf


def to_plain(cfg: Any) -> Any:
    """A DictConfig/ListConfig as plain dicts and lists (resolved); anything else unchanged."""
    if isinstance(cfg, DictConfig) or OmegaConf.is_config(cfg):
        return OmegaConf.to_container(cfg, resolve=True)
    return cfg


def build(spec: dict[str, Any] | DictConfig, **kwargs: Any) -> Any:
    """Instantiate ``spec['_target_']`` with plain-container arguments.

    Arguments arrive as dicts and lists (``_convert_='all'``), never DictConfigs, so
    anything built here pickles as plain data and checkpoints load with weights_only=True.
    """
    spec = dict(to_plain(spec))
    if "_target_" not in spec:
        raise ValueError(f"cannot build {spec}: no _target_ key")
    spec.setdefault("_convert_", "all")
    spec.setdefault("_recursive_", False)
    return instantiate(spec, **kwargs)
