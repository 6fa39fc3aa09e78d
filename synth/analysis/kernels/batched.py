r"""The batched numpy kernel: the scheme with few, cheap solves on stacks of steps.

Against the reference kernel (:mod:`synth.analysis.kernels.reference`, the direct
transcription of the formulas), the same discrete scheme with:

- the slow charts ``Q_k`` from QR factors of ``O^T`` (another basis of the same kernels,
  :func:`chart_basis`) so that ``T^-1`` needs only ``2 n_u`` inverses;
- one LU of the slow stage matrix for all its right-hand sides (the fast drive and the
  coupling's included);
- the observer's stage equations and the adjoint weights of its derivative on ``s n_q``
  unknowns where ``J22`` is of second-order form
  (:func:`synth.analysis.collocation.second_order_propagators`,
  :func:`~synth.analysis.collocation.second_order_adjoint_weights`);
- pairwise products (:func:`synth.analysis.collocation.product`,
  :func:`~synth.analysis.collocation.block_triangular_product`);
- the outer factors of a sensitivity folded into all pieces with one product each, and
  the parameters fitted by Cholesky normal equations where well conditioned
  (:func:`normal_equations`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from modelgen.runtime import GeneratedModel
from synth.analysis import collocation
from synth.analysis.kernels.base import (
    CHART_MAX_COND,
    DomainError,
    DomainState,
    Kernel,
    check_chart,
    derivative_pieces,
    feedback_terms,
)
from synth.analysis.tables import DomainTable

__all__ = ["GRAM_MAX_COND", "BatchedKernel", "chart_basis", "normal_equations"]

Array = np.ndarray

#: Largest condition number (1-norm estimate) of the Gram matrix ``Pi^T Pi`` of the
#: stacked parameter maps for which ``theta`` comes from the normal equations by Cholesky
#: (``cond(Pi)^2``: theta to ~1e4 eps relative, below the fit check); past it, and for a
#: singular Gram matrix, the SVD least squares. The symmetric maps have ``Pi^T Pi = 2 I``.
GRAM_MAX_COND = 1e4


def chart_basis(
    model: GeneratedModel, table: DomainTable, O_mid: Array, charts: Array | None
) -> Array:
    """Orthonormal ``V_k = [V1, Q_k^T]`` ``(N, n_x, n_x)`` of each step's chart.

    Without ``charts``: from the QR factors of ``O^T`` at the step's middle stage
    ``O_mid`` ``(N, 2 n_u, n_x)``, so ``Q_k`` spans ``ker O`` as
    :func:`synth.analysis.output_coordinates.slow_rows`' (another basis of the same
    kernel: ``Phi11`` does not depend on it, up to round-off) and ``V1`` spans ``O^T``.
    With ``charts``: ``V1`` completes the given rows (their chart is checked). Then ``T V
    = [[O V1, O Q^T], [0, I]]`` for every ``O`` of the step, so ``T^-1`` needs only the
    ``2 n_u`` inverse of ``O V1``.
    """
    if charts is None:
        V, _ = np.linalg.qr(np.swapaxes(O_mid, -1, -2), mode="complete")
        return V
    Q = np.asarray(charts, dtype=float)
    W, _ = np.linalg.qr(np.swapaxes(Q, -1, -2), mode="complete")
    ns = Q.shape[-2]
    check_chart(model, table.domain, np.linalg.cond(np.concatenate([O_mid, Q], axis=-2)))
    return np.concatenate([W[..., ns:], np.swapaxes(Q, -1, -2)], axis=-1)


def normal_equations(Pi: Array, p: Array) -> Array | None:
    """``(Pi^T Pi)^-1 Pi^T p`` by Cholesky, or None if ``cond(Pi^T Pi) > GRAM_MAX_COND``.

    None also for a singular (or indefinite to round-off) Gram matrix: a parameter that
    no map reads.
    """
    G = Pi.T @ Pi
    factor, info = lapack.dpotrf(G)
    if info != 0:
        return None
    rcond, info = lapack.dpocon(factor, float(np.max(np.sum(np.abs(G), axis=0))))
    if info != 0 or not rcond * GRAM_MAX_COND >= 1.0:
        return None
    theta, info = lapack.dpotrs(factor, (Pi.T @ p)[:, None])
    return theta[:, 0] if info == 0 else None


def _passive_state(table: DomainTable, n: int) -> DomainState:
    """Plain collocation of ``F_x``: a loop without outputs."""
    prop = collocation.propagators(table.F_x, table.edges)
    K = np.zeros((*table.F_x.shape[:2], 0, n))
    return DomainState(collocation.product(prop.R), table.F_x, K, prop.R, prop, {})


@dataclass(frozen=True)
class BatchedKernel(Kernel):
    """The batched numpy kernel (module docstring); serves every table."""

    def state_factors(
        self,
        model: GeneratedModel,
        table: DomainTable,
        H: Array | None,
        charts: Array | None = None,
    ) -> DomainState:
        """``Phi11(T)`` with ``R = T_r^-1 R_w T_l`` from the block rows of ``R_w``."""
        return self._state(model, table, H, charts)

    def _state(
        self,
        model: GeneratedModel,
        table: DomainTable,
        H: Array | None,
        charts: Array | None = None,
        Z22: Array | None = None,
    ) -> DomainState:
        """:meth:`state_factors`, with the coupling steps if given ``Z22``.

        Given the observer's stage values ``Z22`` ``(N, s, n_x, n_x)``, also the coupling
        steps ``extra["R12"]`` ``(N, n_x, n_x)`` (:meth:`augmented_steps`).

        ``T^-1`` from the ``2 n_u`` blocks ``X = O V1`` (:func:`chart_basis`), one LU of
        the slow stage matrix for all right-hand sides (its own, the fast drive ``C21 w1``
        and, with ``Z22``, the drive ``J12 Z22`` of the coupling), ``R = T_r^-1 R_w T_l``
        from the block rows of ``R_w``, a pairwise product for ``Phi``.
        """
        n, m = model.n_x, model.n_u
        if H is None:
            return _passive_state(table, n)
        assert table.fast is not None  # a controlled table has its fast terms
        E, K, J, Oy, O_edges = feedback_terms(table, H)
        f2, N, s = 2 * m, table.steps, collocation.GAUSS_STAGES
        ns = n - f2
        V = chart_basis(model, table, Oy[:, s // 2], charts)
        V1, V2 = V[..., :f2], V[..., f2:]
        Q = np.ascontiguousarray(np.swapaxes(V2, -1, -2))
        X = Oy @ V1[:, None]  # (N, s, 2m, 2m)
        Oq = Oy @ V2[:, None]  # (N, s, 2m, ns)
        O_l, O_r = O_edges[:-1], O_edges[1:]
        # one batch of 2m x 2m inverses: the stages' and the right edges' X = O V1
        inverses = np.linalg.inv(np.concatenate([X, (O_r @ V1)[:, None]], axis=1))
        X_inv, Xr_inv = inverses[:, :s], inverses[:, s]
        if charts is None:  # cond [O; Q] = cond O <= max(|X|_F, 1) max(|X^-1|_F, 1)
            bound = np.maximum(np.linalg.norm(X[:, s // 2], axis=(-2, -1)), 1.0) * np.maximum(
                np.linalg.norm(X_inv[:, s // 2], axis=(-2, -1)), 1.0
            )
            if not np.all(bound < CHART_MAX_COND):
                sv = np.linalg.svd(X[:, s // 2], compute_uv=False)
                check_chart(
                    model, table.domain, np.maximum(sv[:, 0], 1.0) / np.minimum(sv[:, -1], 1.0)
                )
        P = (Q[:, None] @ J) @ V[:, None]  # Q J V (N, s, ns, n)
        C21 = P[..., :f2] @ X_inv
        C22 = P[..., f2:] - C21 @ Oq
        fast = table.fast
        h = table.h
        S = collocation.stage_matrix(C22, h)
        F21 = C21 @ fast.stage  # (N, s, ns, 2m)
        parts = [np.broadcast_to(np.tile(np.eye(ns), (s, 1)), (N, s * ns, ns))]
        parts.append(collocation.stage_rhs(h, F21))
        drive = None if Z22 is None else -(table.F_u @ (K @ Z22))  # J12 Z22 = -F_u K Z22
        if drive is not None:
            c = drive.shape[-1]
            fast_drive = Oy @ drive  # O J12 Z22 (N, s, 2m, c)
            w1 = fast.weights @ fast_drive.reshape(N, s * 2, m * c)  # rows (pos, vel) x m
            w1 = w1.reshape(N, 1 + s, f2, c)
            F12 = C21 @ w1[:, 1:] + Q[:, None] @ drive
            parts.append(collocation.stage_rhs(h, F12))
        sol = np.linalg.solve(S, np.concatenate(parts, axis=-1)).reshape(N, s, ns, -1)
        Z_slow = sol[..., :ns]
        Z21 = sol[..., ns : ns + f2]
        R_slow = np.eye(ns) + collocation.weighted_sum(h, C22 @ Z_slow)
        R21 = collocation.weighted_sum(h, C22 @ Z21 + F21)
        slow = collocation.Propagators(h=h, R=R_slow, Z=Z_slow, stage_matrix=S)
        # R_w T_l, T_l = [O_l; Q]: rows [fast_step O_l; R21 O_l + R_slow Q]
        top = [fast.step @ O_l]
        bottom = [R21 @ O_l + R_slow @ Q]
        if drive is not None:
            R12_slow = collocation.weighted_sum(h, C22 @ sol[..., ns + f2 :] + F12)
            top.append(w1[:, 0])
            bottom.append(R12_slow)
        Y1 = np.concatenate(top, axis=-1)
        Y2 = np.concatenate(bottom, axis=-1)
        # T_r^-1 Y = V [X_r^-1 (Y1 - O_r V2 Y2); Y2]
        top_x = Xr_inv @ (Y1 - (O_r @ V2) @ Y2)
        RX = V1 @ top_x + V2 @ Y2
        R = np.ascontiguousarray(RX[..., :n])
        extra = {
            "basis": V,
            "E": E,
            "Q": Q,
            "O_edges": O_edges,
            "X_inv": X_inv,
            "Xr_inv": Xr_inv,
            "Oq": Oq,
            "C": np.concatenate([C21, C22], axis=-1),
            "fast_stage": fast.stage,
            "Z21": Z21,
        }
        if drive is not None:
            extra["R12"] = RX[..., n:]
        Phi = collocation.product(R)
        return DomainState(Phi, J, K, R, slow, extra)

    def state_derivative(
        self, model: GeneratedModel, table: DomainTable, st: DomainState
    ) -> tuple[Array, Array]:
        """:func:`~synth.analysis.kernels.base.derivative_pieces` from this kernel's arrays.

        With the chart basis ``V = [V1, V2]`` (:func:`chart_basis`): ``T^-1 = [V1 X^-1,
        V2 - V1 X^-1 O V2]`` at the stages and the right edges, the output columns of
        ``T_l^-1`` are ``V1 (O_l V1)^-1`` (``2 n_u`` inverses), the rows ``(W + G K, Y,
        Yd) T^-1`` come from one stacked product, and ``Zw T_l Phi_k`` from the blocks of
        ``Zw = [[exp(A_out c h), 0], [Z21, Z_slow]]``.
        """
        x = st.extra
        f2, nq = 2 * model.n_u, model.n_q
        V = x["basis"]
        V1, V2 = V[..., :f2], V[..., f2:]
        O_l, O_r = x["O_edges"][:-1], x["O_edges"][1:]
        A_r = V1 @ x["Xr_inv"]
        T_r_slow = V2 - A_r @ (O_r @ V2)
        T_l_fast = V1 @ np.linalg.inv(O_l @ V1)
        B = np.concatenate([table.W + table.G @ st.K, table.Y, table.Yd], axis=-2)
        B1 = (B @ V1[:, None]) @ x["X_inv"]
        BT = np.concatenate([B1, B @ V2[:, None] - B1 @ x["Oq"]], axis=-1)
        prefix = collocation.transition(st.R)[1]
        TP = np.concatenate([O_l, x["Q"]], axis=-2) @ prefix
        assert st.slow is not None  # controlled loops always have a slow block
        Rt = np.empty_like(st.J)
        Rt[..., :f2, :] = x["fast_stage"] @ TP[:, None, :f2]
        Rt[..., f2:, :] = x["Z21"] @ TP[:, None, :f2] + st.slow.Z @ TP[:, None, f2:]
        b_parts = (BT[..., :nq, :], BT[..., nq : 2 * nq, :], BT[..., 2 * nq :, :])
        return derivative_pieces(model, table, st, prefix, A_r, T_r_slow, T_l_fast, b_parts, Rt)

    def error_factors(self, model: GeneratedModel, table: DomainTable, L: Array) -> DomainError:
        """``Phi22(T)`` by a pairwise product of the step propagators.

        The stages are solved on ``s n_q`` unknowns where ``J22`` has the rows ``[J_qq,
        I]`` (a configuration measurement).
        """
        assert table.C is not None
        J = table.F_x - np.asarray(L, dtype=float) @ table.C
        if collocation.second_order(J, model.n_q):
            prop = collocation.second_order_propagators(J, table.edges, model.n_q)
        else:
            prop = collocation.propagators(J, table.edges)
        return DomainError(collocation.product(prop.R), prop, J)

    def error_adjoint_weights(
        self, model: GeneratedModel, table: DomainTable, er: DomainError
    ) -> Array:
        """On ``s n_q`` unknowns where :meth:`error_factors` solved the stages so."""
        if er.prop.stage_matrix is None:  # second_order_propagators
            return collocation.second_order_adjoint_weights(er.prop, er.J, model.n_q)
        return er.prop.adjoint_weights(er.J)

    def augmented_steps(
        self, model: GeneratedModel, table: DomainTable, H: Array | None, L: Array
    ) -> tuple[DomainState, DomainError, Array]:
        """The coupling from the same slow solve as ``Phi11`` (its drive ``J12 Z22``)."""
        er = self.error_factors(model, table, L)
        if H is None:
            n = model.n_x
            return _passive_state(table, n), er, np.zeros((table.steps, n, n))
        st = self._state(model, table, H, Z22=er.prop.Z)
        return st, er, st.extra["R12"]

    def augmented_factor(
        self, model: GeneratedModel, table: DomainTable, H: Array | None, L: Array
    ) -> Array:
        """Pairwise products of the block steps (the zero block never multiplied)."""
        st, er, R12 = self.augmented_steps(model, table, H, L)
        return collocation.block_triangular_product(st.R, R12, er.prop.R)

    def contract(self, alpha: Array, beta: Array, left: Array, right: Array) -> Array:
        """``left`` and ``right`` multiply all pieces at once (one product each)."""
        c, _, a_dim = alpha.shape
        _, b_dim, n = beta.shape
        r, s = left.shape[0], right.shape[1]
        La = np.tensordot(alpha, left, axes=(1, 1))  # (c, a, r)
        Br = beta.reshape(c * b_dim, n) @ right  # (c b, s)
        X = La.reshape(c, a_dim * r).T @ Br.reshape(c, b_dim * s)
        return X.reshape(a_dim, r, b_dim, s).transpose(2, 0, 1, 3).reshape(b_dim * a_dim, r, s)

    def least_squares(self, Pi: Array, p: Array) -> Array:
        """:func:`normal_equations` where well conditioned, else ``numpy.linalg.lstsq``."""
        theta = normal_equations(Pi, p)
        return np.linalg.lstsq(Pi, p, rcond=None)[0] if theta is None else theta
