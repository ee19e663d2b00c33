"""Mechanics models behind one interface (:class:`~contwrench_ros.models.base.Model`), by name.

``MODELS`` maps a model name to its model object; a robot description names
its model with the top-level key ``model:`` (default :data:`DEFAULT_MODEL`),
and ``--model NAME`` on the command line overrides it.  See
``docs/conventions.md`` for the models and their names.
"""
from __future__ import annotations

from contwrench_ros.models.base import CAPABILITIES, ForwardSolution, LinearSystem, Model, WrenchEstimate
from contwrench_ros.models.constant_curvature import MODEL as _CONSTANT_CURVATURE
from contwrench_ros.models.cosserat import MODEL as _COSSERAT

__all__ = ["MODELS", "DEFAULT_MODEL", "get_model", "require_capability", "CAPABILITIES", "Model", "WrenchEstimate", "ForwardSolution",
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


def require_capability(name: str | Model | None, capability: str, where: str) -> Model:
    """The model ``name`` if it provides ``capability`` (a name of :data:`CAPABILITIES`).

    Otherwise ValueError ``"<where> with model '<name>': model '<name>' does not
    provide ..."``; an unknown name raises :func:`get_model`'s ValueError.
    """
    model = get_model(name)
    if capability not in CAPABILITIES:
        raise ValueError(f"capability: unknown {capability!r}; one of {', '.join(CAPABILITIES)}")
    if not model.provides(capability):
        raise ValueError(f"{where} with model {model.name!r}: {model.lacks(capability)}")
    return model
