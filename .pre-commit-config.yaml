# The lint CI runs (.ci/run): `pre-commit install` runs it before each commit; `pre-commit run --all-files` by hand.
# A local hook on the ruff the dev extra installs: nothing is fetched, and the version is the one pyproject.toml pins.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check (pyproject.toml [tool.ruff])
        entry: ruff check --force-exclude
        language: system
        types: [python]
