"""Wendland C2 smoothing kernel (paper eq. 1-2), support 2h, in 1-D, 2-D and 3-D.

W(r, h) = alpha_D (1 - q/2)^4 (2q + 1) for 0 <= q = r/h <= 2, else 0.
The gradient is returned as the scalar ``F(r) = (dW/dr) / r`` so that
``grad_a W_ab = F(r_ab) * r_ab`` needs no division by r (finite at r = 0).
"""
from __future__ import annotations

import math

import jax.numpy as jnp

SUPPORT = 2.0  # kernel radius in units of h


def normalisation(dim: int, h: float) -> float:
  """alpha_D of eq. 2 [1/m^dim]: 3/(4h), 7/(4 pi h^2), 21/(16 pi h^3)."""
  if dim == 1:
    return 3.0 / (4.0 * h)
  if dim == 2:
    return 7.0 / (4.0 * math.pi * h**2)
  if dim == 3:
    return 21.0 / (16.0 * math.pi * h**3)
  raise ValueError(f"kernel dimension must be 1, 2 or 3, got {dim}")


def value(r, h: float, dim: int):
  """W(r) of eq. 1 [1/m^dim] for distances r [m] (any shape)."""
  q = r / h
  t = jnp.clip(1.0 - 0.5 * q, 0.0, None)
  return normalisation(dim, h) * t**4 * (2.0 * q + 1.0)


def gradient_factor(r2, h: float, dim: int):
  """F = (dW/dr)/r from the squared distance r2 [m^2]; grad_a W_ab = F r_ab.

  dW/dr = alpha_D * (-5 q / h) (1 - q/2)^3, so F = -5 alpha_D / h^2 (1 - q/2)^3.
  """
  t = jnp.clip(1.0 - (0.5 / h) * safe_sqrt(r2), 0.0, None)   # 1 - q/2, one multiply
  return (-5.0 * normalisation(dim, h) / h**2) * t**3


def safe_sqrt(r2):
  """sqrt with a finite derivative at 0 (padding pairs sit at r = 0), for reverse mode."""
  return jnp.sqrt(jnp.maximum(r2, jnp.finfo(jnp.result_type(r2)).tiny))
