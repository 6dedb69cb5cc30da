import sys

from sph2p_jax.cli import main

sys.exit(main())
