"""The one wrapper around Hydra instantiation: plain-dict specs in, objects out.

Specs come from configs but also from files anyone can write: a checkpoint's stored
hyper-parameters and a run's ``config.yaml``. Building one must not call arbitrary code
(``{_target_: shutil.copyfile, ...}`` would copy files, and ``weights_only=True`` does not
stop it: the spec is plain data). So every ``_target_`` in a spec, nested ones included, must
name a class inside `ALLOWED_TARGETS`; anything else is refused with its name before anything
is imported or built. Your own class is allowed by registering it first::

    from ustar.utils.build import allow_target
    allow_target("mypkg.encoders.MyEncoder")   # a class, or a package prefix ending in "."

(``python eval.py ... allow_targets=[mypkg.encoders.MyEncoder]`` does the same for eval.py.)
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, OmegaConf

from ustar.errors import UserError

#: Where a ``_target_`` may point: a name ending in "." allows every class below that
#: package, any other entry that one class. ustar itself; the torch optimisers and LR
#: schedulers (conf/model/predictor.yaml: optimizer); the Lightning trainer, callbacks and
#: loggers (conf/trainer, conf/callbacks, conf/logger). `allow_target` adds entries at run time.
ALLOWED_TARGETS: list[str] = ["ustar.", "torch.optim.", "lightning.Trainer",
                              "lightning.pytorch.Trainer", "lightning.pytorch.callbacks.",
                              "lightning.pytorch.loggers."]


class TargetError(UserError):
    """A spec names a ``_target_`` that is not allowed (`ALLOWED_TARGETS`)."""


def allow_target(name: str) -> None:
    """Allow building ``name`` (a class path, or a package prefix ending in ".")."""
    if not isinstance(name, str) or not name.strip(". ") or " " in name:
        raise UserError(f"allow_target({name!r}): give a dotted class path "
                        "(mypkg.MyEncoder) or a package prefix ending in '.' (mypkg.)")
    if name not in ALLOWED_TARGETS:
        ALLOWED_TARGETS.append(name)


def is_allowed(target: str) -> bool:
    """Whether `target` lies inside `ALLOWED_TARGETS` (by name; nothing is imported)."""
    return any(target.startswith(a) if a.endswith(".") else target == a
               for a in ALLOWED_TARGETS)


def _targets(spec: Any) -> Iterator[Any]:
    """Every ``_target_`` value in a nested spec of dicts and lists."""
    if isinstance(spec, dict):
        if "_target_" in spec:
            yield spec["_target_"]
        for value in spec.values():
            yield from _targets(value)
    elif isinstance(spec, list | tuple):
        for value in spec:
            yield from _targets(value)


def check_targets(spec: Any) -> None:
    """Refuse a spec any of whose ``_target_`` entries is not an allowed class.

    Raises:
        TargetError: naming the first target that is not allowed.
    """
    for target in _targets(to_plain(spec)):
        if not isinstance(target, str) or not is_allowed(target):
            raise TargetError(
                f"refusing to build _target_={target!r}: only classes inside "
                f"{ALLOWED_TARGETS} are built from configs and checkpoints; if you trust "
                "it, register it first (ustar.utils.build.allow_target, or "
                "allow_targets=[...] on eval.py; docs/reliability.md)")
        try:
            cls = get_class(target)  # imports inside the allowed packages only
        except (ImportError, ValueError) as err:
            raise TargetError(f"_target_={target!r} is not a class that can be imported "
                              f"({err}); check the spelling in the config") from None
        if not _defined_in_allowed(cls):
            # a name inside an allowed package that reaches a class defined elsewhere
            # (ustar.api.np.memmap is numpy.memmap): the prefix alone would let it through
            raise TargetError(
                f"refusing to build _target_={target!r}: it resolves to "
                f"{_location(cls)}, which lies outside {ALLOWED_TARGETS}; name the class "
                "where it is defined, and register that if you trust it "
                "(ustar.utils.build.allow_target; docs/reliability.md)")


def _location(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _defined_in_allowed(cls: type) -> bool:
    """Whether `cls` itself is allowed: defined below an allowed package, or an allowed class.

    An entry naming one class allows that class wherever it is defined
    (``lightning.Trainer`` is ``lightning.pytorch.trainer.trainer.Trainer``).
    """
    if any(_location(cls).startswith(a) for a in ALLOWED_TARGETS if a.endswith(".")):
        return True
    for name in ALLOWED_TARGETS:
        if not name.endswith("."):
            try:
                if get_class(name) is cls:
                    return True
            except (ImportError, ValueError):
                continue
    return False


def to_plain(cfg: Any) -> Any:
    """A DictConfig/ListConfig as plain dicts and lists (resolved); anything else unchanged."""
    if isinstance(cfg, DictConfig) or OmegaConf.is_config(cfg):
        return OmegaConf.to_container(cfg, resolve=True)
    return cfg


def build(spec: dict[str, Any] | DictConfig, **kwargs: Any) -> Any:
    """Instantiate ``spec['_target_']`` with plain-container arguments.

    Arguments arrive as dicts and lists (``_convert_='all'``), never DictConfigs, so
    anything built here pickles as plain data and checkpoints load with weights_only=True.

    Raises:
        TargetError: a ``_target_`` in the spec (nested ones too) is not allowed.
    """
    spec = dict(to_plain(spec))
    if "_target_" not in spec:
        raise ValueError(f"cannot build {spec}: no _target_ key")
    check_targets(spec)
    spec.setdefault("_convert_", "all")
    spec.setdefault("_recursive_", False)
    return instantiate(spec, **kwargs)
