"""Floor 4, research: the paper's experiments, palpation maps, calibration, figures.

Imports only floors 0-3 (not :mod:`contwrench_ros.online`, its neighbour on floor 4).
"""
