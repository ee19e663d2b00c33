"""Unit constants shared by every floor (SI; ROS times are integer nanoseconds)."""
from __future__ import annotations

#: Nanoseconds per second: ROS stamps and the node clocks count integer nanoseconds.
NS_PER_S = 1_000_000_000
