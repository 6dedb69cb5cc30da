"""Shared set-up: float64 available (tests choose float32 or float64 per state), and one
JAX compilation cache for the session.

The cache: many tests compile the same programs (the same small scenes, through the API,
the command line and its subprocesses, the notebooks). JAX's persistent compilation cache
(``JAX_COMPILATION_CACHE_DIR``, read by jax itself and inherited by every subprocess the
tests start) lets the second compile of a program load the first one's executable. It is a
fresh directory per session, removed at the end: no test reads an executable that an
earlier session (or another jax build) wrote. A user's own ``JAX_COMPILATION_CACHE_DIR``
is left alone. Measured: tests/test_cli.py with tests/test_resume.py 174 s without, 125 s
with (2-core CPU, docs/performance.md).
"""
import atexit
import os
import shutil
import sys
import tempfile

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
  _CACHE = tempfile.mkdtemp(prefix="sph2p-jax-test-cache-")
  atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)
  os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE
  # programs that compile in under half a second are not worth a file
  os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
