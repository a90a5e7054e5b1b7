#!/usr/bin/env bash
# Set-up and entry point for a fresh machine: creates .venv, installs kfstudio with its
# development extras (once, or again when pyproject.toml changes), then runs the command.
#   bash dev.sh kfstudio demo      open the studio on the shipped sample
#   bash dev.sh test [ARGS]        run the whole test suite (pytest ARGS)
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.kfstudio-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -e ".[dev]"
  touch "$stamp"
fi
export PATH="$PWD/.venv/bin:$PATH"
cmd=${1:-test}
shift || true
case "$cmd" in
  test) exec python -m pytest "$@" ;;
  *) exec "$cmd" "$@" ;;
esac
