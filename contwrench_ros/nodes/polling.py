"""High-rate message paths that do not wake the executor once per message.

rclpy's executor rebuilds and scans its wait set for every message it hands
to a callback; at 1 kHz on two topics that overhead alone costs most of a
core. The package's nodes therefore read their high-rate inputs in a
dedicated loop thread:

* :class:`InputReader` creates the subscriptions on the node's own rcl handle
  but not through ``Node.create_subscription``: the node does not list them, so
  no executor ever waits on them or calls back. Being subscriptions of the node
  itself, their topic names are resolved by the node: every remap rule
  (global, ``<node>:from:=to``, ``__ns``, ``__node``) applies, and the process
  has one node in the graph. The loop blocks in a wait set on just these
  subscriptions (``wait``, as ``rclpy.wait_for_message`` does) and takes every
  queued message straight from the DDS reader (``take_all``), the way the
  executor itself takes them.
* :class:`LoopThread` runs ``step()`` until stopped: each pass handles
  whatever has queued and says how long to sleep before the next pass. The
  nodes stop it before the context is shut down (see ``runner.run_node``).

Parameters, services and diagnostics stay on the node's executor. The loop
and the executor's callbacks share the node's state under the node's lock.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["InputReader", "LoopThread", "PolledSubscription", "sensor_data_qos"]


def sensor_data_qos(depth: int) -> QoSProfile:
    """``qos_profile_sensor_data`` (best effort, volatile) with a deeper history.

    At 1 kHz the sensor-data depth of 5 holds 5 ms: a writer or reader thread
    delayed longer than that on a busy machine loses samples. Best effort still
    matches every sensor-data peer.
    """
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)


class PolledSubscription:
    """A subscription of a node that no executor knows: messages are taken, never called back."""

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile, raw: bool = False) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.type_support import check_is_valid_msg_type

        check_is_valid_msg_type(msg_type)
        with node.handle:
            self.handle = _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
        self.msg_type = msg_type
        self.raw = raw

    @property
    def topic_name(self) -> str:
        """The fully resolved (remapped) topic name."""
        with self.handle:
            return self.handle.get_topic_name()

    def get_publisher_count(self) -> int:
        with self.handle:
            return self.handle.get_publisher_count()

    def destroy(self) -> None:
        self.handle.destroy_when_not_in_use()


class InputReader:
    """Polled subscriptions on ``node``'s own handle, outside every executor."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._subscriptions: dict[str, PolledSubscription] = {}
        self._wait_set = None

    @property
    def node(self) -> Node:
        return self._node

    def subscribe(self, msg_type, topic: str, qos: QoSProfile, raw: bool = False) -> PolledSubscription:
        """A subscription whose messages :meth:`take_all` returns (it never calls back).

        ``topic`` is resolved by the node (relative to its namespace, remapped
        by its rules). With ``raw`` the messages are the serialized CDR bytes.
        """
        sub = PolledSubscription(self._node, msg_type, topic, qos, raw=raw)
        self._subscriptions[topic] = sub
        return sub

    def wait(self, timeout: float) -> None:
        """Block until a message is queued on one of the subscriptions, or ``timeout`` s.

        The GIL is released while waiting; spurious returns are harmless (the
        caller just finds nothing to take).
        """
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        subs = list(self._subscriptions.values())
        try:
            if self._wait_set is None:
                self._wait_set = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, self._node.context.handle)
            wait_set = self._wait_set
            wait_set.clear_entities()
            for sub in subs:
                wait_set.add_subscription(sub.handle)
            wait_set.wait(int(timeout * 1e9))
        except InvalidHandle:  # destroyed during shutdown
            time.sleep(timeout)

    @staticmethod
    def take_all(sub: PolledSubscription, limit: int = 10_000) -> list:
        """Every message queued on ``sub`` (oldest first), at most ``limit``."""
        return [message for message, _ in InputReader.take_all_received(sub, limit)]

    @staticmethod
    def take_all_received(sub: PolledSubscription, limit: int = 10_000) -> list[tuple]:
        """Every queued ``(message, received_ns)`` of ``sub``, oldest first, at most ``limit``.

        ``received_ns`` is the middleware's reception time of the message
        (system clock, ns), so ``time.time_ns() - received_ns`` is how long it
        has waited in this process; where the middleware gives none (0), the
        take time. With a ``raw`` subscription this is cheap (a few
        microseconds a message): a caller can deserialize only the messages it
        will use (``rclpy.serialization.deserialize_message``).
        """
        out = []
        try:
            with sub.handle:
                take = sub.handle.take_message
                while len(out) < limit:
                    taken = take(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    received = taken[1].get('received_timestamp') or 0
                    out.append((taken[0], received or time.time_ns()))
        except InvalidHandle:  # destroyed during shutdown
            pass
        return out

    def publisher_count(self, topic: str) -> int:
        sub = self._subscriptions.get(topic)
        return 0 if sub is None else sub.get_publisher_count()

    def destroy(self) -> None:
        """Destroy the subscriptions (before the node: they hold its handle)."""
        if self._wait_set is not None:
            self._wait_set.destroy_when_not_in_use()
            self._wait_set = None
        for sub in self._subscriptions.values():
            sub.destroy()
        self._subscriptions.clear()


class LoopThread:
    """Calls ``step() -> float`` in a daemon thread until :meth:`stop`, sleeping the seconds it returns.

    An exception in ``step`` goes to ``on_error`` and the loop goes on, unless
    ``context`` has been shut down meanwhile (an external shutdown): then the
    loop ends quietly, since nothing can be published or logged to rosout.
    """

    def __init__(self, step: Callable[[], float], name: str, error_pause: float = 0.01,
                 on_error: Callable[[BaseException], None] | None = None, context=None) -> None:
        self._step = step
        self._error_pause = float(error_pause)
        self._stop = threading.Event()
        self._on_error = on_error
        self._context = context
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                pause = self._step()
            except Exception as exc:  # noqa: BLE001 - a bug must not end the input path silently
                if self._stop.is_set() or (self._context is not None and not self._context.ok()):
                    return
                if self._on_error is not None:
                    self._on_error(exc)
                pause = self._error_pause
            if pause > 0.0:
                time.sleep(pause)

    def stop(self, timeout: float = 2.0) -> None:
        """Ask the loop to end and wait for it (at most ``timeout`` s)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)
