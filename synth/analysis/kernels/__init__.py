"""Kernels of :class:`synth.analysis.linearization.OrbitLinearization`: one scheme, three ways.

- :mod:`~synth.analysis.kernels.base`: the :class:`Kernel` interface and what the
  kernels share (result types, the chart check, the derivative assembly).
- :mod:`~synth.analysis.kernels.batched`: :class:`BatchedKernel`, numpy on stacks of
  steps with few and cheap solves; serves every table.
- :mod:`~synth.analysis.kernels.compiled`: :class:`CompiledKernel`, the batched kernel
  with the observer block and the full ``Phi_a`` in one C call per domain
  (:mod:`synth.analysis.compiled`); serves measured, underactuated loops with a
  configuration measurement.
- :mod:`~synth.analysis.kernels.reference`: :class:`ReferenceKernel`, the formulas as
  written, to check and time the others against.

:func:`default_kernel` chooses once per linearization: the compiled kernel where it
serves, else the batched one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from modelgen.runtime import GeneratedModel
from synth.analysis.kernels.base import (
    CHART_MAX_COND,
    DomainError,
    DomainState,
    Kernel,
    check_chart,
)
from synth.analysis.kernels.batched import BatchedKernel
from synth.analysis.kernels.compiled import CompiledKernel
from synth.analysis.kernels.reference import ReferenceKernel
from synth.analysis.tables import DomainTable

__all__ = [
    "CHART_MAX_COND",
    "DomainState",
    "DomainError",
    "Kernel",
    "BatchedKernel",
    "CompiledKernel",
    "ReferenceKernel",
    "check_chart",
    "default_kernel",
]


def default_kernel(model: GeneratedModel, controller: Any, tables: Sequence[DomainTable]) -> Kernel:
    """:class:`CompiledKernel` if it serves ``tables``, else :class:`BatchedKernel`."""
    kernel = CompiledKernel()
    return kernel if kernel.serves(model, controller, tables) else BatchedKernel()
