#!/usr/bin/env bash
# The whole test suite: lint, types (strict on the package), then pytest.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
source "$(dirname "${BASH_SOURCE[0]}")/system-deps.sh"
ruff check .
ruff format --check .
mypy
pytest "$@"
