r"""Analytic test functions with exact gradients and Laplacians.

=================  =============================================================
``sine``           :math:`A = A_0 \sin(\mathbf k\cdot\mathbf x + \phi)` (plane wave)
``sine_product``   :math:`A = A_0 \prod_i \sin(k_i x_i + \phi_i)`
``polynomial``     :math:`A = c_0 + \mathbf g\cdot\mathbf x + \tfrac12\mathbf x^T H\mathbf x`
                   (degree ≤ 2; evaluated on open boxes)
=================  =============================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PlaneWave", "SineProduct", "Polynomial"]


@dataclass(frozen=True)
class PlaneWave:
    """A₀ sin(k·x + φ); |k| = 2π/λ."""

    wave_vector: np.ndarray
    amplitude: float = 1.0
    phase: float = 0.0

    @property
    def gradient_scale(self) -> float:
        """A₀|k|, the scale that non-dimensionalises gradient errors."""
        return self.amplitude * float(np.linalg.norm(self.wave_vector))

    def value(self, x):
        return self.amplitude * np.sin(x @ self.wave_vector + self.phase)

    def gradient(self, x):
        phase = np.cos(x @ self.wave_vector + self.phase)
        return self.amplitude * phase[:, None] * self.wave_vector

    def laplacian(self, x):
        return -float(self.wave_vector @ self.wave_vector) * self.value(x)


@dataclass(frozen=True)
class SineProduct:
    """A₀ Π_i sin(k_i x_i + φ_i)."""

    wave_vector: np.ndarray
    amplitude: float = 1.0
    phase: float = 0.0

    @property
    def gradient_scale(self) -> float:
        return self.amplitude * float(np.linalg.norm(self.wave_vector))

    def _factors(self, x):
        arg = x * self.wave_vector + self.phase
        return np.sin(arg), np.cos(arg)

    def value(self, x):
        s, _ = self._factors(x)
        return self.amplitude * np.prod(s, axis=1)

    def gradient(self, x):
        s, c = self._factors(x)
        out = np.empty_like(x, dtype=float)
        for i in range(x.shape[1]):
            others = np.prod(np.delete(s, i, axis=1), axis=1)
            out[:, i] = self.amplitude * self.wave_vector[i] * c[:, i] * others
        return out

    def laplacian(self, x):
        return -float(self.wave_vector @ self.wave_vector) * self.value(x)


@dataclass(frozen=True)
class Polynomial:
    """c₀ + g·x + ½ xᵀHx (H symmetric); exact reproduction tests."""

    constant: float
    linear: np.ndarray
    hessian: np.ndarray

    @property
    def gradient_scale(self) -> float:
        return max(float(np.linalg.norm(self.linear)), 1.0)

    def value(self, x):
        return self.constant + x @ self.linear + 0.5 * np.einsum("ai,ij,aj->a", x, self.hessian, x)

    def gradient(self, x):
        return np.broadcast_to(self.linear, x.shape) + x @ self.hessian

    def laplacian(self, x):
        return np.full(x.shape[0], float(np.trace(self.hessian)))

