# Sourced by the set-up commands: creates the project's virtual environment on first use and
# keeps it in step with pyproject.toml. torch is installed first, pinned, because any range lets
# pip choose a multi-GB CUDA build.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${FORCEKIT_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"
stamp="$VENV/.forcekit-installed"
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
want="$(sha256sum "$ROOT/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    "$VENV/bin/python" -m pip install --quiet "torch==2.13.0"
    "$VENV/bin/python" -m pip install --quiet -e "$ROOT[dev]"
    echo "$want" > "$stamp"
fi
# The package is installed editable, so pip compiled none of its bytecode; compile it here
# (only what changed), so that every process (the CLI, each pool worker's fork server) starts
# from bytecode even where PYTHONDONTWRITEBYTECODE keeps Python from writing it.
"$VENV/bin/python" -m compileall -q -j 0 \
    "$ROOT/schemas" "$ROOT/sessions" "$ROOT/acquisition" "$ROOT/dataset" "$ROOT/estimators" \
    "$ROOT/cli" "$ROOT/forcekit_pytest" >/dev/null
export PATH="$VENV/bin:$PATH"
cd "$ROOT"
