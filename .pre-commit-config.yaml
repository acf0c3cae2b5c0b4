# pre-commit install  (then every commit runs the hooks; `pre-commit run --all-files` by hand)
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7  # the ruff release the project is checked with
    hooks:
      - id: ruff-check  # `ruff check` with pyproject.toml's [tool.ruff] settings
