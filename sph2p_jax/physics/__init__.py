"""The model: the particle state, the kernel, and the paper's equations as pure functions
(eos: eq. 9-11; continuity: eq. 3-4; momentum: eq. 5-8; walls; shifting) with the
coefficients they read (params.Physics). Nothing here knows about neighbour lists, time
steps or files. Importing the package imports no module of it (config reads ``choices``
before jax is loaded)."""
