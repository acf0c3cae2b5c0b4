"""The PX4 fixture settings (`tests/px4_fixture.yaml`) as a plain dict, for the PX4 tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

FIXTURE_YAML = Path(__file__).with_name("px4_fixture.yaml")


def load_fixture(path: Path = FIXTURE_YAML) -> dict[str, Any]:
    """The fixture settings: logging rates, start time, airframe, synthetic flight, tolerances."""
    settings = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    assert isinstance(settings, dict)
    return settings  # type: ignore[return-value]


FIXTURE = load_fixture()
