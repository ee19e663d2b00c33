"""The constant-curvature kinematics under its historical name.

The formulas live in :mod:`contwrench_ros.models.constant_curvature.kinematics`;
this name is that very module (not a copy), so ``contwrench_ros.kinematics.X``
and ``from contwrench_ros.kinematics import X`` keep working.
"""
import sys

from .models.constant_curvature import kinematics as _module

sys.modules[__name__] = _module
