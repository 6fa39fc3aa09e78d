"""The BMI engine's settings that callers choose: the transient cap and the solver options.

This module imports no solver, so that option and file-format modules (and the
processes that only read a design and simulate it) can name the engine's defaults
without loading cvxpy or Clarabel; :mod:`synth.synthesis.bmi` uses the same objects.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

__all__ = ["KAPPA", "DEFAULT_SOLVER_OPTIONS"]

#: Default transient cap ``kappa`` of ``I <= W <= kappa I``: the certificate then allows
#: ``||A^k||_2 <= sqrt(kappa) rate^k``, at most 30x growth.
KAPPA = 900.0
#: Clarabel options of :func:`~synth.synthesis.bmi.bmi_step` when the caller passes
#: none: one thread (the PSD blocks are small and dense) and Clarabel's own default
#: tolerances, stated so that every default solve sets them (a warm-started solver
#: otherwise keeps the tolerances of its previous solve). The numpy recheck of every
#: solution decides acceptance, not these tolerances.
DEFAULT_SOLVER_OPTIONS: Mapping[str, Any] = MappingProxyType(
    {
        "max_threads": 1,
        "tol_gap_abs": 1e-8,
        "tol_gap_rel": 1e-8,
        "tol_feas": 1e-8,
    }
)
