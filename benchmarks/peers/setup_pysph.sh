#!/usr/bin/env bash
# Build PySPH (Cython + OpenMP) from PyPI into a private venv for peer benchmarks.
#
#   PEERS_DIR=/tmp/peers bash benchmarks/peers/setup_pysph.sh
#
# Creates $PEERS_DIR/pysph-venv (default /tmp/peers/pysph-venv).  The versions
# below are the ones that built on Python 3.11 / Debian 12 / gcc 12:
#   pysph 1.0b2 (the only 1.x on PyPI; its pyproject needs numpy>=2),
#   Cython 3.x, numpy 2.x, cyarray (needed at *build* time for its .pxd files;
#   missing it gives "'cyarray/carray.pxd' not found"), compyle, mako, pytools,
#   beaker.  Cython<3 + numpy<2 does NOT work (gpu_nnps_base.cpp: PyArrayObject
#   has no member named 'data').
set -euo pipefail

PEERS_DIR="${PEERS_DIR:-/tmp/peers}"
PY="${PYTHON:-python3.11}"
VENV="$PEERS_DIR/pysph-venv"
mkdir -p "$PEERS_DIR"

t0=$(date +%s)
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
PIP="$VENV/bin/pip"
# --no-cache-dir: a cached cyarray wheel built against another numpy breaks
# at import ("numpy.dtype size changed"), and we want an honest build time.
export PIP_NO_CACHE_DIR=1
"$PIP" install -q -U pip setuptools wheel
# Build-time dependencies first (we build without isolation).
"$PIP" install -q "cython>=3,<4" "numpy>=2,<3" mako beaker pytools "compyle>=0.8"
# cyarray is a Cython extension: build it against the numpy just installed.
"$PIP" install -q --no-build-isolation --no-binary cyarray "cyarray"
# PySPH itself (~21 Cython modules, compiled with -fopenmp; a few minutes).
MAKEFLAGS="-j$(nproc)" "$PIP" install --no-build-isolation "pysph==1.0b2"
t1=$(date +%s)

"$VENV/bin/python" - <<'EOF'
import pysph, compyle, numpy, Cython
import cyarray.carray  # fails if cyarray was built against another numpy
import pysph.base.nnps  # a compiled pysph module
print("pysph", pysph.__version__, "compyle", compyle.__version__,
      "numpy", numpy.__version__, "Cython", Cython.__version__)
from compyle.config import get_config
print("openmp available:", get_config().use_openmp is not None)
EOF
echo "setup_pysph: done in $((t1 - t0)) s -> $VENV"
