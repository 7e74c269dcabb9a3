# The checks .ci/run makes, before each commit: `pip install -e ".[test,dev]"`, then
# `pre-commit install` once. Both hooks run the ruff and mypy of the active environment
# (language: system), so they work offline; their configuration is in pyproject.toml.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        files: ^(src|tests|benchmarks)/
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
        files: ^(src|tests|benchmarks)/
      - id: mypy
        name: mypy src/adaptarm
        entry: mypy
        language: system
        types_or: [python, pyi]
        files: ^src/adaptarm/
        pass_filenames: false
