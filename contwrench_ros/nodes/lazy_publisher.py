"""A publisher that does not serialize while nobody subscribes (issue 24, the node's own cost).

rclpy's ``Publisher.publish`` serializes the message and hands it to the
middleware with the GIL held; in the estimator at 1 kHz that was the largest
single share of the input thread's time (docs/performance.md, *The estimator
node's own cost*), and most of it went to secondary topics nobody listened to.
:class:`PublishWhenSubscribed` wraps a publisher: ``publish`` is a no-op while
the publisher has no matched subscription, the count re-read at most every
``refresh_s`` seconds (a new subscriber gets messages within that time; a
subscriber that leaves costs at most that long of publishing into nothing).
"""
from __future__ import annotations

import time
from typing import Any, Callable

__all__ = ["PublishWhenSubscribed", "lazy_publisher", "REFRESH_S"]

REFRESH_S = 0.1  # s between two reads of the subscriber count


class PublishWhenSubscribed:
    """``publish(msg)`` on ``publisher`` only while it has subscribers; ``skipped`` counts the others."""

    def __init__(self, publisher: Any, refresh_s: float = REFRESH_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.publisher = publisher
        self.refresh_s = float(refresh_s)
        self._clock = clock
        self._next_check = -float("inf")
        self._wanted = False
        self.skipped = 0

    @property
    def topic_name(self) -> str:
        return self.publisher.topic_name

    def wanted(self) -> bool:
        """True when the last read of the subscriber count (at most ``refresh_s`` old) found one."""
        now = self._clock()
        if now >= self._next_check:
            self._wanted = self.publisher.get_subscription_count() > 0
            self._next_check = now + self.refresh_s
        return self._wanted

    def publish(self, msg: Any) -> bool:
        """Publish ``msg`` if anybody subscribes; True when it was published."""
        if not self.wanted():
            self.skipped += 1
            return False
        self.publisher.publish(msg)
        return True


def lazy_publisher(node: Any, msg_type: Any, topic: str, qos: Any,
                   refresh_s: float = REFRESH_S) -> PublishWhenSubscribed:
    """``node.create_publisher(msg_type, topic, qos)`` wrapped in :class:`PublishWhenSubscribed`."""
    return PublishWhenSubscribed(node.create_publisher(msg_type, topic, qos), refresh_s)
