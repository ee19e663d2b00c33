"""Floor 1, input and output: rosbag2 bags of the package's topics.

Imports only :mod:`contwrench_ros.core`.
"""
