"""Floor 0, the core: the robot description, linear algebra, joint-name matching, child processes.

Imports nothing else of the package. Everything above may use it.
"""
