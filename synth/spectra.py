"""Eigenvalues ordered by modulus and spectral radii: one definition for every result type."""

from __future__ import annotations

import numpy as np

__all__ = ["by_modulus", "eigenvalues", "spectral_radius"]


def by_modulus(values: np.ndarray) -> np.ndarray:
    """``values`` sorted by decreasing modulus (stable for equal moduli)."""
    return values[np.argsort(-np.abs(values), kind="stable")]


def eigenvalues(A: np.ndarray) -> np.ndarray:
    """Eigenvalues of the square ``A`` by decreasing modulus."""
    return by_modulus(np.linalg.eigvals(A))


def spectral_radius(A: np.ndarray) -> float:
    """``max |eig(A)|`` of the square ``A``."""
    return float(np.max(np.abs(np.linalg.eigvals(A))))
