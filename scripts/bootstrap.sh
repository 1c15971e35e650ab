#!/usr/bin/env bash
# Make (or reuse) the project's virtual environment .venv with Python >= 3.12 and install
# pm_birl with its dev extra. Finds Python on PATH first, then through pyenv (these machines
# have python3 = 3.11 and Python 3.12 under pyenv); prefers 3.12, the version
# developed on. Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."

find_python() {
  for cand in python3.12 python3.13 python3; do
    if command -v "$cand" >/dev/null 2>&1 &&
       "$cand" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' 2>/dev/null; then
      command -v "$cand"; return 0
    fi
  done
  if command -v pyenv >/dev/null 2>&1; then
    for v in $(pyenv versions --bare 2>/dev/null | grep -E '^3\.(1[2-9])(\.|$)' | sort -V); do
      p="$(PYENV_VERSION=$v pyenv which python3 2>/dev/null)" && { echo "$p"; return 0; }
    done
  fi
  return 1
}

VENV="${PM_BIRL_VENV:-.venv}"
if [ ! -x "$VENV/bin/python" ]; then
  PY="$(find_python)" || { echo "bootstrap: no Python >= 3.12 found (tried PATH and pyenv)" >&2; exit 1; }
  echo "bootstrap: creating $VENV with $PY ($("$PY" --version))"
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e ".[dev]"
echo "bootstrap: $("$VENV/bin/python" --version) in $VENV, pm_birl $("$VENV/bin/python" -c 'import pm_birl; print(pm_birl.__version__)')"
