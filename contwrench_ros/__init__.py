"""contwrench_ros: intrinsic wrench estimation for multi-segment continuum robots.

Implements K. Xu and N. Simaan, "Intrinsic Wrench Estimation and Its
Performance Index for Multisegment Continuum Robots", IEEE T-RO, 2010 (doi 10.1109/TRO.2010.2046924):
the wrench at the distal end disk is estimated from the axial forces measured
on the backbones.

The tree is its architecture: each subpackage is a floor and imports only
the floors below it (``test/package/test_seam_layout.py`` holds the rule).

====  ==========================  ==================================================
floor package                     what
====  ==========================  ==================================================
0     ``core``                    robot description, linear algebra, names, child processes
1     ``io``, ``models``          bags; mechanics models behind small protocols
2     ``estimation``              estimate (15)-(17), chi (23), priors, covariance
3     ``sim``                     scenarios, phantom, lab-like recordings
4     ``research``, ``online``    experiments, calibration, plots; the nodes' rclpy-free cores
5     ``commands``, ``nodes``     the ``contwrench`` command line and the ROS 2 nodes
====  ==========================  ==================================================

Nothing below floor 5 imports rclpy.
"""

__version__ = "0.1.0"
