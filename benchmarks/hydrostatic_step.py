"""Time per step of the 2-D hydrostatic tank (0.6 x 0.4 m, water 0.3 m) at dp 0.02 and 0.01,
single- and two-phase: `python benchmarks/hydrostatic_step.py`."""
import sys, time, jax
sys.path.insert(0, "/work/main")
from sph2p_jax import api
from sph2p_jax.numerics import driver, health
for dp in (0.02, 0.01):
  for air in (False, True):
    cfg = {"scene": {"dp": dp, "tank": [0.6, 0.4], "air": air, "water": [{"origin": [0, 0], "size": [0.6, 0.3]}]}, "time": {"t_end": 1.0}}
    sc = api.build(cfg); s = api.make_search(sc)
    r = driver.Runner(sc.physics, s, sc.limits, 64)
    st = sc.state; nb = r.allocate(st); hl = health.initial(1e3, st.density.dtype)
    t0 = time.perf_counter(); fn = r.compiled(st, nb, hl); comp = time.perf_counter() - t0
    st, nb, hl = fn(st, nb, hl); jax.block_until_ready(st.time)
    t0 = time.perf_counter()
    for _ in range(6): st, nb, hl = fn(st, nb, hl)
    jax.block_until_ready(st.time); el = (time.perf_counter() - t0) / 384
    print(f"dp={dp} air={air} N={st.n} {el*1e3:.2f} ms/step {st.n/el/1e6:.2f} M p-s/s compile {comp:.1f} s dt {float(st.dt_prev):.2e}")
