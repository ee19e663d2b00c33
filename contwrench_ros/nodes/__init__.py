"""ROS 2 nodes of contwrench_ros: thin rclpy adapters over the mechanics core.

Executables: ``wrench_estimator``, ``load_cell_sim`` and ``haptic_bridge``
(``ros2 run contwrench_ros <name>``). Only modules in this package import rclpy.
"""
