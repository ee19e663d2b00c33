"""Floor 4, online: the rclpy-free cores of the nodes (pairing, staying current, haptics, rod worker, markers).

Each is tested without DDS; the nodes in :mod:`contwrench_ros.nodes` only wire them to ROS.
Imports only floors 0-3 (not :mod:`contwrench_ros.research`, its neighbour on floor 4).
"""
