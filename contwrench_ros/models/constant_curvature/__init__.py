"""The constant-curvature model of the paper; :data:`MODEL` is its interface object."""
from .model import MODEL, ConstantCurvature

__all__ = ["MODEL", "ConstantCurvature"]
