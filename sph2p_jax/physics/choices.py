"""The named choices of a scene, in one place: config.SCHEMA validates the TOML against
them and the modules that implement each choice check their arguments against the same
tuples. Free of jax (config imports it before jax is loaded). The defaults are not the
first entries: they live in config.SCHEMA alone (docs/configuration.md).
"""
WALL_MODELS = ("mirror", "dbc", "adami", "mdbc")   # walls.py
WALL_SLIPS = ("free_slip", "no_slip")            # walls.py
WALL_CONFINE = ("none", "air", "all")            # walls.py: which fluid the tank bounds
MOTIONS = ("linear", "sinusoidal")               # motion.py: how a block of scene.moving moves
PRESSURE_FORMS = ("interface", "printed", "impedance")   # momentum.py, eq. 5
DIFFUSION_FORMS = ("fourtakas", "molteni", "antuono")   # continuity.py, eq. 4
VISCOSITY_FORMS = ("all_pairs", "monaghan")     # momentum.py, eq. 7
SHIFTING = ("none", "air", "all")                # shifting.py
C_AIR_RULES = ("ideal_gas", "equal_b", "ratio")  # params.py: real air, eq. 10-11, a ratio
TIME_SCHEMES = ("verlet", "symplectic", "kick_drift")   # integrator.py: eq. 12-13, DualSPHysics' Symplectic, kick-drift
PRESSURE_METHODS = ("extrapolated", "interpolated")   # probes.py
NEIGHBOUR_FORMATS = ("ordered_sparse", "sparse", "dense")   # neighbours.py, rhs.py
NEIGHBOUR_METHODS = ("auto", "sorted_cells", "cell_list", "all_pairs")   # neighbours.py, cells.py
