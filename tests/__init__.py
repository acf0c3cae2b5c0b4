"""The test suite (``python -m pytest``; markers in pyproject.toml)."""
