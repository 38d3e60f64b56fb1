# The checks of scripts/lint.sh (but mypy) on the files of each commit, with the tools of
# the lint extra in .venv (./scripts/setup.sh installs them). Enable with:
#   .venv/bin/pre-commit install
# The formatters rewrite what they change; add the result and commit again.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --force-exclude
        language: system
        types_or: [python, pyi]
      - id: clang-format
        name: clang-format
        entry: .venv/bin/clang-format -i
        language: system
        files: ^(src/core/.*\.(h|cpp|inc)|src/lfdvr/kernels/.*\.(h|cu)|tests/cuda_emulator\.cpp)$
