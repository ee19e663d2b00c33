"""The constant-curvature model of the paper; :data:`MODEL` is its interface object."""
from contwrench_ros.models.constant_curvature.model import MODEL, ConstantCurvature

__all__ = ["MODEL", "ConstantCurvature"]
