# `pip install pre-commit && pre-commit install` runs these on every commit (as mmdet3d does with
# flake8 / isort); the ruff version is the one pinned in pyproject.toml's test extra.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.16.9
    hooks:
      - id: ruff
        args: [--fix]
  - repo: https://github.com/pre-commit/pre-commit-hooks
    rev: v5.0.0
    hooks:
      - id: trailing-whitespace
      - id: end-of-file-fixer
      - id: check-yaml
      - id: check-merge-conflict
