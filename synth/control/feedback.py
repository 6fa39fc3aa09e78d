"""What a feedback law offers the simulator and the analysis: the :class:`Controller` protocol.

:class:`~synth.control.virtual_constraints.VirtualConstraintController` (state feedback,
states ``(n_x,)``) and :class:`~synth.control.observer.Observer` (controller plus
observer, states ``(x, x_hat)`` of size ``2 n_x``) both satisfy it; so does any user
feedback that gives :func:`synth.sim.hybrid.simulate` its ``control`` and
``vector_field`` callables (those run on the scipy route).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from modelgen.runtime import GeneratedModel
from synth.errors import InvalidInput

__all__ = ["Controller", "require_model"]


@runtime_checkable
class Controller(Protocol):
    """A feedback law of one generated model.

    Attributes:
        model: The model it controls.
    """

    model: GeneratedModel

    def simulation_options(self) -> dict[str, Any]:
        """Keyword options of :func:`synth.sim.hybrid.simulate` for this feedback.

        ``control(domain, t, x)`` (N m, ``(n_u,)``) and/or ``vector_field(domain, t, x)``
        (the closed-loop ``dx``), and optionally ``p``: the plant's parameters the field
        assumes (default the model's), which the contact forces then use too.
        """
        ...


def require_model(model: GeneratedModel, **carriers: Any) -> None:
    """Check that every object passed (a controller, observer, orbit) is for ``model``.

    Objects carry their model (``.model``); an argument ``model`` beside them must be the
    same model (the same object or the same content hash).

    Raises:
        InvalidInput: One line naming the object and both models.
    """
    for what, carrier in carriers.items():
        other = getattr(carrier, "model", None)
        if other is None or other is model:
            continue
        if other.name != model.name or other.meta["hash"] != model.meta["hash"]:
            raise InvalidInput(
                f"{model.name}: the {what} is for model {other.name} "
                f"(hash {other.meta['hash'][:12]}, not {model.meta['hash'][:12]})"
            )
