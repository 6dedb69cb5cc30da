"""How the model is solved: the pair loop (rhs) and its reductions, the time-step limit
(eq. 14), jax-md's neighbour lists and their lifecycle, the integrators and the one
rollout (eq. 12-13), the health record, and the host-side driver of compiled chunks."""
