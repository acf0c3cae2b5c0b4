"""Offline JSBSim c172x data generation (SPEC §1): pure numpy + jsbsim, no torch or Hydra.

Every function here takes the dataset definition as a plain dict (the resolved
``conf/generator/c172x.yaml``); `ustar.data.generate` is the Hydra app and the public API.
"""

from ustar.data.generation.sim import GenerationError, simulate_episode
from ustar.data.generation.validate import validate_spec

__all__ = ["GenerationError", "simulate_episode", "validate_spec"]
