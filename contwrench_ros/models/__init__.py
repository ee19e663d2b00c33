"""Mechanics models of the robot (constant curvature, Cosserat rod)."""
