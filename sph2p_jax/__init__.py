"""sph2p_jax: two-phase (air-water) weakly compressible SPH in JAX (Wan et al. 2016, 2P CMS)."""
__version__ = "0.1.0"

from sph2p_jax.api import build, load_scene, make_search, read_run, simulate  # noqa: E402,F401
