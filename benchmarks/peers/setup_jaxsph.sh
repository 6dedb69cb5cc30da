#!/usr/bin/env bash
# Install jax-sph 0.1.0 (PyPI) into a private Python 3.10 venv for peer benchmarks.
#
#   PEERS_DIR=/tmp/peers bash benchmarks/peers/setup_jaxsph.sh
#
# jax-sph 0.1.0 declares Requires-Python ">=3.9,<=3.11" -- note that "<=3.11"
# excludes 3.11.1+ (so the project's 3.11.7 is refused: "Ignored the following
# versions that require a different python version") -- and pins
# jax[cpu]==0.4.29 / jaxlib==0.4.29.  We therefore need a 3.10 (or 3.9)
# interpreter: $PYTHON310 if given, else pyenv's 3.10.x, else python3.10 on
# PATH, else (if uv is installed) `uv python find/install 3.10`.
set -euo pipefail

PEERS_DIR="${PEERS_DIR:-/tmp/peers}"
VENV="$PEERS_DIR/jaxsph-venv"
mkdir -p "$PEERS_DIR"

find_py310() {
    if [ -n "${PYTHON310:-}" ]; then echo "$PYTHON310"; return; fi
    local c
    for c in "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.10*/bin/python3.10; do
        [ -x "$c" ] && { echo "$c"; return; }
    done
    if command -v python3.10 >/dev/null 2>&1; then
        # pyenv shim: only usable if a 3.10 is really installed
        if python3.10 -c 'import sys; assert sys.version_info[:2] == (3, 10)' 2>/dev/null; then
            command -v python3.10; return
        fi
    fi
    if command -v uv >/dev/null 2>&1; then
        uv python find 3.10 2>/dev/null && return
        uv python install 3.10 >&2 && uv python find 3.10 && return
    fi
    return 1
}

PY=$(find_py310) || { echo "setup_jaxsph: no Python 3.10 found" >&2; exit 1; }
echo "setup_jaxsph: using $PY ($("$PY" -V 2>&1))"

t0=$(date +%s)
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
export PIP_NO_CACHE_DIR=1     # honest install time, no stale wheels
"$VENV/bin/pip" install -q -U pip
# Pulls jax/jaxlib 0.4.29 (CPU), numpy 2.2.x, scipy, matscipy, jraph, omegaconf,
# h5py, pandas, pyvista + vtk (~140 MB; only used for VTK output).
"$VENV/bin/pip" install -q "jax-sph==0.1.0"
t1=$(date +%s)

"$VENV/bin/python" - <<'EOF'
import importlib.metadata as md
import jax, numpy
import jax_sph.solver, jax_sph.case_setup, jax_sph.partition  # noqa: F401
print("jax-sph", md.version("jax-sph"), "jax", jax.__version__,
      "numpy", numpy.__version__, "devices", jax.devices())
EOF
echo "setup_jaxsph: done in $((t1 - t0)) s -> $VENV"
