r"""The compiled kernel: the batched kernel with the observer and ``Phi_a`` in C.

:class:`CompiledKernel` is :class:`~synth.analysis.kernels.batched.BatchedKernel` with
four parts replaced by one C call per domain (:mod:`synth.analysis.compiled`, the same
formulas fused per step): the full ``Phi_a(T)``, the steps of ``Phi11`` with what its
derivative reuses, the observer's stage solve and the adjoint weights of its
derivative. It serves loops whose every table :func:`synth.analysis.compiled.applies`
to (a controller and a configuration measurement: ``J22`` of second-order form).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.analysis import collocation, compiled
from synth.analysis.kernels.base import CHART_MAX_COND, DomainError, DomainState, edge_outputs
from synth.analysis.kernels.batched import BatchedKernel
from synth.analysis.tables import DomainTable

__all__ = ["CompiledKernel"]

Array = np.ndarray


@dataclass(frozen=True)
class CompiledKernel(BatchedKernel):
    """The compiled kernel (module docstring)."""

    def serves(self, model: GeneratedModel, controller: Any, tables: Sequence[DomainTable]) -> bool:
        """A controlled loop whose every table :func:`synth.analysis.compiled.applies` to."""
        return controller is not None and all(compiled.applies(model, t) for t in tables)

    def state_factors(
        self,
        model: GeneratedModel,
        table: DomainTable,
        H: Array | None,
        charts: Array | None = None,
    ) -> DomainState:
        """The steps in one C call, their product in numpy.

        Given ``charts``, or for a chart past the cheap bound, the batched kernel (as
        :meth:`augmented_factor`).
        """
        if H is None or charts is not None:
            return super().state_factors(model, table, H, charts)
        steps = compiled.state_steps(model, table, H)
        if not steps.bound < CHART_MAX_COND:
            return super().state_factors(model, table, H, charts)
        f2 = 2 * model.n_u
        assert table.fast is not None  # compiled.applies: a controlled, measured table
        extra = {
            "basis": steps.V,
            "E": steps.E,
            "Q": np.ascontiguousarray(np.swapaxes(steps.V[..., f2:], -1, -2)),
            "O_edges": edge_outputs(table, H),
            "X_inv": steps.X_inv,
            "Xr_inv": steps.Xr_inv,
            "Oq": steps.Oq,
            "C": steps.C,
            "fast_stage": table.fast.stage,
            "Z21": steps.Z21,
        }
        slow = collocation.Propagators(
            h=table.h, R=steps.R_slow, Z=steps.Z_slow, stage_matrix=steps.S
        )
        return DomainState(collocation.product(steps.R), steps.J, steps.K, steps.R, slow, extra)

    def state_derivative(
        self, model: GeneratedModel, table: DomainTable, st: DomainState
    ) -> tuple[Array, Array]:
        """The pieces in one C call from the state's arrays (either kernel's layout).

        Each inner edge's two pieces are one (:func:`synth.analysis.compiled.state_pieces`).
        """
        x = st.extra
        assert st.slow is not None  # controlled loops always have a slow block
        arrays = {
            "K": st.K, "E": x["E"], "V": x["basis"], "X_inv": x["X_inv"],
            "Xr_inv": x["Xr_inv"], "Oq": x["Oq"], "C": x["C"], "Z21": x["Z21"],
            "Z_slow": st.slow.Z, "O_edges": x["O_edges"],
        }  # fmt: skip
        return compiled.state_pieces(model, table, st.R, arrays)

    def error_factors(self, model: GeneratedModel, table: DomainTable, L: Array) -> DomainError:
        """The reduced stage solve and the pairwise product in one C call."""
        J, prop = compiled.observer_propagators(model, table, L)
        return DomainError(collocation.product(prop.R), prop, J)

    def error_adjoint_weights(
        self, model: GeneratedModel, table: DomainTable, er: DomainError
    ) -> Array:
        """:func:`synth.analysis.compiled.observer_adjoint_weights` of the kept matrices."""
        assert table.C is not None
        return compiled.observer_adjoint_weights(model, er.prop, er.J, table.C.shape[-2])

    def measured_stages(self, model: GeneratedModel, table: DomainTable, Z: Array) -> Array:
        """``C Z`` from the configuration rows of ``Z`` (``C`` has no velocity columns)."""
        assert table.C is not None
        p = model.n_q
        return table.C[..., :p] @ Z[..., :p, :]

    def augmented_factor(
        self, model: GeneratedModel, table: DomainTable, H: Array | None, L: Array
    ) -> Array:
        """One C call; a chart past the cheap bound goes to the batched kernel's check.

        The C kernel bounds ``cond [O; Q]`` by ``max(|X|_F, 1) max(|X^-1|_F, 1)``; past
        ``CHART_MAX_COND`` the batched kernel recomputes the domain and checks the chart
        exactly (it raises, or the bound was loose).
        """
        if H is None:
            return super().augmented_factor(model, table, H, L)
        Phi, bound = compiled.augmented_factor(model, table, H, L)
        return Phi if bound < CHART_MAX_COND else super().augmented_factor(model, table, H, L)
