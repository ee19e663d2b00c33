"""The constant-curvature statics under its historical name.

The formulas live in :mod:`contwrench_ros.models.constant_curvature.statics`;
this name is that very module (not a copy).
"""
import sys

from .models.constant_curvature import statics as _module

sys.modules[__name__] = _module
