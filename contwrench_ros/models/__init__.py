"""Mechanics models behind one interface (:class:`~contwrench_ros.models.base.Model`), by name.

``MODELS`` maps a model name to its model object; a robot description names
its model with the top-level key ``model:`` (default :data:`DEFAULT_MODEL`),
and ``--model NAME`` on the command line overrides it.  See
``docs/conventions.md`` for the models and their names.
"""
from __future__ import annotations

from contwrench_ros.models.base import ForwardSolution, LinearSystem, Model, WrenchEstimate
from contwrench_ros.models.constant_curvature import MODEL as _CONSTANT_CURVATURE
from contwrench_ros.models.cosserat import MODEL as _COSSERAT

__all__ = ["MODELS", "DEFAULT_MODEL", "get_model", "Model", "WrenchEstimate", "ForwardSolution",
           "LinearSystem"]

DEFAULT_MODEL = "constant_curvature"

MODELS: dict[str, Model] = {
    _CONSTANT_CURVATURE.name: _CONSTANT_CURVATURE,
    _COSSERAT.name: _COSSERAT,
}


def get_model(name: str | Model | None = None) -> Model:
    """The model registered under ``name`` (None: the default); a Model passes through.

    An unknown name raises ValueError listing the models there are.
    """
    if isinstance(name, Model):
        return name
    if name is None:
        name = DEFAULT_MODEL
    try:
        return MODELS[name]
    except (KeyError, TypeError):
        raise ValueError(f"model: unknown model {name!r}; the models are: {', '.join(sorted(MODELS))}") from None
