#!/usr/bin/env bash
# The whole test suite: lint, types (strict on the package), then pytest.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
ruff check .
ruff format --check .
mypy
pytest "$@"
