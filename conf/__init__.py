"""The Hydra configs, shipped inside the package as ``ustar.conf`` (pyproject.toml)."""
