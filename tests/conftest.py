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


# Where the suite's time goes: SPH2P_COMPILE_REPORT=FILE writes, per test, the seconds JAX
# spent tracing, lowering and compiling in this process (subprocesses are not counted), the
# programs loaded from the session's compilation cache and the compile time they saved, and
# prints the totals. Off by default; used to decide which tests to merge or shrink
# (docs/performance.md, "The test suite").
_REPORT = os.environ.get("SPH2P_COMPILE_REPORT")
if _REPORT:
  import json
  import time
  from collections import defaultdict

  import pytest

  _EVENTS = {"/jax/core/compile/jaxpr_trace_duration": "trace",
             "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
             "/jax/core/compile/backend_compile_duration": "compile",
             # a program loaded from the session's cache: the compile it was spared
             "/jax/compilation_cache/compile_time_saved_sec": "cache_saved"}
  _per_test = defaultdict(lambda: defaultdict(float))
  _per_function = defaultdict(lambda: defaultdict(float))
  _current = ["(collection)"]

  def _listener(event, duration, fun_name=None, **_):
    kind = _EVENTS.get(event)
    if kind:
      _per_test[_current[0]][kind] += duration
      if kind == "cache_saved":
        _per_test[_current[0]]["cache_hits"] += 1
        _per_function[str(fun_name)]["cache_hits"] += 1
      if kind == "compile":
        _per_test[_current[0]]["programs"] += 1
        _per_function[str(fun_name)]["compile"] += duration
        _per_function[str(fun_name)]["programs"] += 1

  jax.monitoring.register_event_duration_secs_listener(_listener)

  @pytest.hookimpl(hookwrapper=True)
  def pytest_runtest_protocol(item, nextitem):
    _current[0] = item.nodeid
    start = time.perf_counter()
    yield
    _per_test[item.nodeid]["wall"] += time.perf_counter() - start

  def pytest_sessionfinish(session, exitstatus):
    with open(_REPORT, "w") as f:
      json.dump({"tests": _per_test, "functions": _per_function}, f, indent=1, sort_keys=True)
    tot = defaultdict(float)
    for rec in _per_test.values():
      for k, v in rec.items():
        tot[k] += v
    print(f"\ncompile report ({_REPORT}): " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(tot.items())))
