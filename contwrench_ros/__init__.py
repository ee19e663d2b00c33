"""contwrench_ros: intrinsic wrench estimation for multi-segment continuum robots.

Implements K. Xu and N. Simaan, "Intrinsic Wrench Estimation and Its
Performance Index for Multisegment Continuum Robots", IEEE T-RO, 2010 (doi 10.1109/TRO.2010.2046924):
the wrench at the distal end disk is estimated from the axial forces measured
on the backbones.

The mechanics core (robot, kinematics, statics, estimation, ...) is plain
numpy/scipy and never imports rclpy; the ROS 2 nodes live in
:mod:`contwrench_ros.nodes`.
"""

__version__ = "0.1.0"
