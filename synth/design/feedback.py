r"""The gauge-invariant feedback measure of a virtual-constraint controller on its orbit.

On the orbit the feedback ``u = Gamma(x, xi)`` linearizes to ``du/dx = K`` with
``K = -(H G)^-1 H W`` at every stage time of the linearization's mesh, with ``G``
``(n_q, n_u)`` and ``W`` ``(n_q, n_x)`` the H-independent orbit terms tabulated there
(:class:`~synth.analysis.tables.DomainTable`). ``H -> T H`` leaves ``K`` unchanged, so
``max_k ||K_k||_2`` measures the feedback of a controller whatever its gauge.

A descent on rho alone lets this measure grow without bound (the decoupling matrix
``H G`` becomes nearly singular), so the controller synthesis caps it: as a linearized
constraint of each BMI step on the largest stage gains (:func:`feedback_constraint`,
``d sigma = u1^T dK v1`` with ``dK = -(H G)^-1 dH (W + G K)``) and as a rejection of
trials whose true measure exceeds the cap.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from synth.analysis.linearization import OrbitLinearization
from synth.design.options import FEEDBACK_LINEAR_MARGIN, FEEDBACK_ROWS

__all__ = ["feedback_gains", "feedback_measure", "feedback_constraint"]

FloatArray = np.ndarray


def _stage_gains(lin: OrbitLinearization, xi: Mapping[str, FloatArray] | None) -> list[dict]:
    """Per domain: ``K``, ``E = (H G)^-1``, ``V = W + G K`` and the SVD of K per stage."""
    out = []
    for tab in lin.tables:
        H = lin.H(xi, tab.domain)
        assert H is not None
        E = np.linalg.inv(H @ tab.G)
        K = -E @ (H @ tab.W)
        U, s, Vt = np.linalg.svd(K, full_matrices=False)
        out.append({"domain": tab.domain, "table": tab, "E": E, "K": K, "U": U, "s": s, "Vt": Vt})
    return out


def feedback_gains(
    lin: OrbitLinearization, xi: Mapping[str, FloatArray] | None = None
) -> dict[str, FloatArray]:
    """``||du/dx||_2`` at every stage time of every domain, ``(N, s)`` per domain.

    ``du/dx = K = -(H G)^-1 H W`` of the virtual-constraint feedback on the orbit
    (:mod:`synth.analysis.linearization`). Gauge invariant: ``H -> T H`` leaves ``K``
    unchanged. Units: N m/rad and N m s/rad mixed.
    """
    return {g["domain"]: g["s"][..., 0] for g in _stage_gains(lin, xi)}


def feedback_measure(lin: OrbitLinearization, xi: Mapping[str, FloatArray] | None = None) -> float:
    """The largest ``||du/dx||_2`` over the orbit (:func:`feedback_gains`)."""
    return max(float(np.max(v)) for v in feedback_gains(lin, xi).values())


def feedback_constraint(
    lin: OrbitLinearization,
    xi: Mapping[str, FloatArray],
    maps: Mapping[str, FloatArray],
    limit: float,
    rows: int = FEEDBACK_ROWS,
    margin: float = FEEDBACK_LINEAR_MARGIN,
) -> tuple[FloatArray, FloatArray]:
    """Linearized ``sigma_max(K_k) <= (1 - margin) limit`` on the ``rows`` largest stages.

    Returns ``(G, h)`` with ``G @ Delta <= h`` over the parameters ``theta`` of ``maps``.
    ``G[k] = d sigma_max(K_k)/d theta`` (``u1^T dK v1``), and
    ``h[k] = max((1 - margin) limit - sigma_k, 0)``, so ``Delta = 0`` stays feasible.
    """
    stages = _stage_gains(lin, xi)
    m, n_q = lin.model.n_u, lin.model.n_q
    flat = [
        (float(s), v, idx)
        for v, g in enumerate(stages)
        for idx, s in np.ndenumerate(g["s"][..., 0])
    ]
    flat.sort(key=lambda item: -item[0])
    n_theta = next(iter(maps.values())).shape[1]
    G = np.zeros((rows, n_theta))
    h = np.zeros(rows)
    for k, (sigma, v, idx) in enumerate(flat[:rows]):
        g = stages[v]
        tab = g["table"]
        u1 = g["U"][idx][:, 0]
        v1 = g["Vt"][idx][0]
        a = g["E"][idx].T @ u1  # (m,)
        b = (tab.W[idx] + tab.G[idx] @ g["K"][idx]) @ v1  # (n_q,)
        grad_H = -np.outer(a, b)  # d sigma / d H  (m, n_q)
        G[k] = maps[g["domain"]].T @ grad_H.ravel(order="F")
        h[k] = max((1.0 - margin) * limit - sigma, 0.0)
    assert m * n_q == maps[stages[0]["domain"]].shape[0]
    return G, h
