"""Many hybrid simulations at once: :func:`simulate_batch` on threads.

Each simulation of a batch is exactly one :func:`synth.sim.hybrid.simulate` call; the
batch only decides where they run. On the compiled route the C integration of a
continuous phase releases the GIL, so threads integrate phases in parallel while the
event and contact bookkeeping between them (Python) takes turns. The scipy route's
Python fields keep per-instance buffers, so a batch on that route runs in the calling
thread, one simulation after the other.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.feedback import Controller
from synth.errors import HybridSimulationError, InvalidInput
from synth.sim.disturbance import Disturbance, push_points
from synth.sim.hybrid import simulate
from synth.sim.records import Simulation
from synth.sim.stepper import compiled_loop

__all__ = ["simulate_batch"]

Array = np.ndarray


def simulate_batch(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    x0s: Any,
    *,
    disturbances: Sequence[Sequence[Disturbance]] | None = None,
    workers: int = 2,
    errors: str = "raise",
    **options: Any,
) -> list[Simulation | HybridSimulationError]:
    """:func:`simulate` for ``N`` initial states and/or ``N`` sets of pushes, on threads.

    Each simulation is exactly the single call ``simulate(model, controller, domain, x0,
    disturbances=..., **options)``. On the compiled route the C integration releases the
    GIL, so the threads run the continuous phases in parallel (the event and contact
    bookkeeping between them is Python and takes turns); the scipy route runs in this
    thread alone.

    Args:
        model: As in :func:`simulate`.
        controller: As in :func:`simulate`.
        domain: Domain of every first step.
        x0s: Initial states ``(N, n)``, or one state ``(n,)`` for all.
        disturbances: ``N`` lists of pushes, one per simulation (a push map); ``None``:
            none.
        workers: Threads (1: one after the other, in this thread).
        errors: ``"raise"``: the first failed simulation's error (in input order) is
            raised; ``"return"``: it takes that simulation's place in the list (push
            maps count falls, they do not stop on them).
        **options: Other keyword arguments of :func:`simulate`.

    Returns:
        One :class:`Simulation` (or, with ``errors="return"``, the
        ``HybridSimulationError``) per simulation, in input order.
    """
    if errors not in ("raise", "return"):
        raise InvalidInput(f"errors must be 'raise' or 'return', got {errors!r}")
    if workers < 1:
        raise InvalidInput(f"workers must be >= 1, got {workers}")
    states = np.atleast_2d(np.asarray(x0s, dtype=float))
    pushes = [()] * len(states) if disturbances is None else [tuple(d) for d in disturbances]
    if len(states) == 1 and len(pushes) > 1:
        states = np.repeat(states, len(pushes), axis=0)
    if len(pushes) != len(states):
        raise InvalidInput(
            f"{model.name}: {len(states)} initial states but {len(pushes)} sets of pushes"
        )
    points = push_points([d for ds in pushes for d in ds])

    def one(item: tuple[Array, tuple[Disturbance, ...]]) -> Simulation | HybridSimulationError:
        x0, push = item
        try:
            return simulate(model, controller, domain, x0, disturbances=push, **options)
        except HybridSimulationError as error:
            if errors == "raise":
                raise
            return error

    explicit = options.get("control") is not None or options.get("vector_field") is not None
    compiled = (
        options.get("integrator", "auto") != "scipy"
        and not explicit
        and compiled_loop(model, controller, domain, options.get("p"), points) is not None
    )
    items = list(zip(states, pushes, strict=True))
    if workers == 1 or len(items) <= 1 or not compiled:
        # the scipy route's Python fields keep per-instance buffers: one thread
        return [one(item) for item in items]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, items))
