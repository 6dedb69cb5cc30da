"""Shared set-up: float64 available (tests choose float32 or float64 per state)."""
import os
import sys

import jax

jax.config.update("jax_enable_x64", True)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
