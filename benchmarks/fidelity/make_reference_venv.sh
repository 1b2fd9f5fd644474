#!/usr/bin/env bash
# Builds the reference stack Safety-Gymnasium 1.0.0 stepped (gymnasium 0.28.1, mujoco 2.3.3,
# numpy 1.23.5) in a side virtualenv, outside the project's install. Usage:
#   benchmarks/fidelity/make_reference_venv.sh [DIR]     (default: $MOSDB_HOME/reference-venv)
set -euo pipefail
DIR="${1:-${MOSDB_HOME:-$HOME/.mosdb}/reference-venv}"
PY="${PY:-python3}"
if [ ! -x "$DIR/bin/python" ]; then
    "$PY" -m venv "$DIR"
fi
"$DIR/bin/pip" install --quiet "numpy==1.23.5" "mujoco==2.3.3" "gymnasium[mujoco]==0.28.1"
"$DIR/bin/python" -c "import mujoco, gymnasium, numpy; print('reference venv:', mujoco.__version__, gymnasium.__version__, numpy.__version__)"
