"""``wrench_rod``, ``wrench_rod_correction``, ``wrench_corrected``: the rod beside the 1 kHz stream.

With ``rod_rate`` > 0 the constant-curvature estimator also asks the
Cosserat rod (:mod:`contwrench_ros.online.rod_worker`, a worker process) for the
wrench of one sample every ``1 / rod_rate`` s, and publishes
(geometry_msgs/WrenchStamped, frame_id of ``wrench``, output QoS of ``wrench``):

* ``wrench_rod``: the rod's estimate of that sample, stamped with the
  sample's stamp, as soon as the worker answers (latency: the rod solve,
  a few ms warm, docs/performance.md, plus up to one sample period of the input loop);
* ``wrench_rod_correction``: ``dW = W_rod - W_cc`` of the same sample and
  stamp: what the rod changes in the constant-curvature estimate there;
* ``wrench_corrected``: at the rate of ``wrench`` (1 kHz) and right after
  it, same stamp: ``wrench + dW(x)``, the rod's newest answer continued in
  the state to this sample x = [tau, psi] with its sensitivity (issue 25,
  :mod:`contwrench_ros.online.rod_continuation`: ``W_rod(x0) + G (x - x0)``
  within the trusted radius, counted ``corrected_state``; beyond it the
  first-order step is cut at the radius, ``corrected_extrapolated``; an
  answer without sensitivity: the correction continued linearly in the
  stamp, ``corrected_time``), as long as the newest answer's sample is at
  most ``rod_timeout`` older than the one corrected (older: not published,
  counted ``corrected_stale``).  A rod answer at chi above ``max_chi`` (the
  estimator's, else 100) or more than ``rod_jump_force`` from the
  continued answer is published on ``wrench_rod`` but not used (counted
  ``rod_flagged/<chi|jump>``); ``rod_trust_force`` is the second-order error
  the trusted radius allows.  ``rod_behind`` is true while the worker
  answers fewer than 80 % of ``rod_rate`` samples a second.  A corrected
  wrench beyond ``max_wrench_force`` / ``max_wrench_torque`` is not
  published (``corrected_implausible``).

The tare offset is that of ``wrench`` (``wrench_corrected`` = tared CC +
dW); ``wrench_rod`` and the correction are untared. A sample the rod cannot
answer (not converged, implausible beyond ``max_wrench_force`` /
``max_wrench_torque``, rejected input) publishes nothing and is counted by
reason (``rod_failed/<reason>``); the next one starts cold. The worker
starts with the node and needs about 1 s (numba's cache) to a minute (first
compile) before its first answer; until then ``wrench_corrected`` is not
published. ``rod_steps`` (default 16) sets the worker's RK4 steps per segment.
"""
from __future__ import annotations

import threading
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped

from contwrench_ros.nodes.diagnostics import DurationStats, RateMeter
from contwrench_ros.nodes.messages import fill_wrench, wrench_to_msg
from contwrench_ros.nodes.polling import LoopThread
from contwrench_ros.nodes.runner import declare_schema
from contwrench_ros.online.estimator_parameters import MAX_ROD_RATE, SCHEMA as ESTIMATOR_SCHEMA
from contwrench_ros.online.rod_continuation import MAX_CHI, StateContinuation, anchor_state, state_of
from contwrench_ros.online.rod_offers import OfferSchedule
from contwrench_ros.online.rod_worker import RodResult, RodWorker, RodWorkerError, correction
from contwrench_ros.online.pairing import ReasonCounter, wrench_is_plausible

__all__ = ["RodPublisher", "MAX_ROD_RATE"]

POLL_TIMEOUT = 0.05  # s the result thread waits for an answer before it checks for shutdown
BEHIND = 0.8  # the worker answers fewer than this share of rod_rate: rod_behind


class RodPublisher:
    """The rod worker, its three topics and its counts; ``enabled`` False: nothing at all."""

    # in the estimator's schema
    PARAMETERS = ("rod_rate", "rod_timeout", "rod_steps", "rod_trust_force", "rod_jump_force")

    def __init__(self, node, robot, frame_id: str, qos, rate: float, timeout: float, options: dict,
                 max_force: float, max_torque: float, continuation: dict | None = None) -> None:
        self.node = node
        self.enabled = rate > 0.0
        self.period_ns = int(1e9 / rate) if self.enabled else 0
        self.timeout_ns = int(timeout * 1e9)
        self.failed = ReasonCounter()
        self.published = 0
        self.offers = OfferSchedule(self.period_ns) if self.enabled else None
        self.corrected = 0
        self.corrected_stale = 0
        self.corrected_implausible = 0
        self.max_force, self.max_torque = float(max_force), float(max_torque)
        self.served = dict.fromkeys(("state", "extrapolated", "time"), 0)  # which continuation served
        self.flagged = ReasonCounter()
        self.continuation = StateContinuation(timeout_ns=self.timeout_ns, max_gap_ns=2 * self.period_ns,
                                              **(continuation or {}))
        self.worker_errors = 0
        self.solve = DurationStats()  # the worker's time per sample [ns]
        self.latency = DurationStats()  # offer to publication of wrench_rod [ns]
        self.meter = RateMeter(time.monotonic_ns())
        self._lock = threading.Lock()
        self._rod_msg = wrench_to_msg(np.zeros(6), 0, frame_id)
        self._correction_msg = wrench_to_msg(np.zeros(6), 0, frame_id)
        self._corrected_msg = wrench_to_msg(np.zeros(6), 0, frame_id)
        self.worker: RodWorker | None = None
        self._thread: LoopThread | None = None
        if not self.enabled:
            return
        self.rod_pub = node.create_publisher(WrenchStamped, "wrench_rod", qos)
        self.correction_pub = node.create_publisher(WrenchStamped, "wrench_rod_correction", qos)
        self.corrected_pub = node.create_publisher(WrenchStamped, "wrench_corrected", qos)
        self.worker = RodWorker(robot, max_force=max_force, max_torque=max_torque, **options)
        self._thread = LoopThread(self._step, "wrench_estimator_rod", error_pause=0.5,
                                  on_error=self._on_error, context=node.context)

    @classmethod
    def declare(cls, node, robot, frame_id: str, qos, options: dict, max_force: float,
                max_torque: float) -> "RodPublisher":
        """Declare the rod parameters (``rod_rate``, ``rod_timeout``, ``rod_steps``, ``rod_trust_force``,
        ``rod_jump_force``) on ``node`` from the estimator's schema."""
        p = declare_schema(node, ESTIMATOR_SCHEMA, cls.PARAMETERS)
        rate, timeout, steps = float(p["rod_rate"]), float(p["rod_timeout"]), int(p["rod_steps"])
        trust, jump = float(p["rod_trust_force"]), float(p["rod_jump_force"])
        # the estimator's max_chi (issue 23) when it is declared, else the continuation's own constant
        max_chi = float(node.get_parameter("max_chi").value) if node.has_parameter("max_chi") else MAX_CHI
        if rate > 0.0 and robot.model != "constant_curvature":
            raise ValueError(f"rod_rate: the rod corrects the constant-curvature stream; this estimator's "
                             f"model is already {robot.model!r} (set rod_rate 0)")
        if rate > 0.0 and not timeout > 0.0:
            raise ValueError("rod_timeout: must be > 0 with rod_rate > 0")
        return cls(node, robot, frame_id, qos, rate, timeout, dict(options, steps=steps), max_force,
                   max_torque, dict(trust_force=trust, jump_force=jump, max_chi=max_chi))

    def set_limits(self, max_force: float, max_torque: float) -> None:
        """Live ``max_wrench_force`` / ``max_wrench_torque`` for the worker's answers."""
        self.max_force, self.max_torque = float(max_force), float(max_torque)
        if self.enabled:
            try:
                self.worker.set_limits(max_force, max_torque)
            except RodWorkerError as exc:
                self._on_error(exc)

    def start(self) -> None:
        if self.enabled:
            self.worker.start()
            self._thread.start()

    def stop(self) -> None:
        if self.enabled:
            self._thread.stop()
            self.worker.stop()

    # ------------------------------------------------------------ input loop side
    def offer(self, stamp: int, psi: np.ndarray, tau: np.ndarray, cc_wrench: np.ndarray, now: int,
              sliding: np.ndarray | None = None) -> None:
        """Hand the worker this sample (and its sliding directions) if it is idle and an offer is due
        (node ns; :class:`~contwrench_ros.online.rod_offers.OfferSchedule`: the 1 / rod_rate grid, or at
        once after a sample served past half the trusted radius)."""
        if not self.enabled or not self.offers.due(now):
            return
        try:
            taken = self.worker.offer(stamp, psi, tau, cc_wrench, sliding)
        except RodWorkerError as exc:
            self._on_error(exc)
            return
        if taken:
            self.offers.taken(now)

    def publish_corrected(self, wrench: np.ndarray, stamp: int, psi: np.ndarray | None = None,
                          tau: np.ndarray | None = None, raw: np.ndarray | None = None) -> None:
        """``wrench_corrected`` = ``wrench`` + dW(x), right after ``wrench`` (same stamp).

        ``psi``, ``tau`` (the sample) and ``raw`` (its untared CC wrench) let the
        rod's answer be continued in the state; without them, in time.
        """
        if not self.enabled:
            return
        x = None if psi is None or tau is None or raw is None else state_of(psi, tau)
        with self._lock:
            dW, how = self.continuation.correct(stamp, x, None if raw is None else np.asarray(raw, float))
            reach = self.continuation.reach
        self.offers.served(reach)
        if dW is None:
            if how == "stale":
                self.corrected_stale += 1
            return
        corrected = wrench + dW
        if not wrench_is_plausible(corrected, self.max_force, self.max_torque):
            self.corrected_implausible += 1  # never an unbounded (or NaN) wrench out
            return
        self.served[how] += 1
        self.corrected_pub.publish(fill_wrench(self._corrected_msg, corrected.tolist(), stamp))
        self.corrected += 1

    # ------------------------------------------------------------ result thread
    def _step(self) -> float:
        result = self.worker.poll(POLL_TIMEOUT)
        if result is not None:
            self._on_result(result)
        elif not self.worker.alive:
            raise RodWorkerError("the rod worker exited")
        return 0.0

    def _on_result(self, result: RodResult) -> None:
        self.solve.add(int(result.solve_s * 1e9))
        if not result.ok:
            self.failed.count(result.reason.split(":")[0] or "failed")
            return
        dW = correction(result)
        if not (np.isfinite(result.wrench).all() and np.isfinite(dW).all()):  # the worker checks; a guard
            self.failed.count("non-finite estimate")
            return
        x, G = (None, None) if result.psi is None or result.tau is None else \
            anchor_state(result.psi, result.tau, result.sensitivity)
        with self._lock:
            flag = self.continuation.add(result.stamp, x, result.wrench, result.cc_wrench, G, result.chi)
        if flag:
            self.flagged.count(flag)
        self.rod_pub.publish(fill_wrench(self._rod_msg, result.wrench.tolist(), result.stamp))
        self.correction_pub.publish(fill_wrench(self._correction_msg, dW.tolist(), result.stamp))
        self.latency.add(time.time_ns() - result.offered_wall_ns)
        self.published += 1
        self.meter.tick(time.monotonic_ns())

    def _on_error(self, exc: BaseException) -> None:
        self.worker_errors += 1
        self.node.get_logger().error(f"rod worker: {exc}", throttle_duration_sec=5.0)

    def diagnostics(self) -> dict:
        """Values for the estimator's diagnostics (empty when off)."""
        if not self.enabled:
            return {}
        solve_mean, solve_max = self.solve.read()
        latency_mean, latency_max = self.latency.read()
        rate = self.meter.rate(time.monotonic_ns())  # once: reading the meter restarts its window
        values = {
            "rod_rate_setting_hz": 1e9 / self.period_ns,
            "rod_ready": self.worker.ready,
            "rod_start_s": self.worker.start_s,
            "rod_offered": self.offers.offered,
            "rod_offered_early": self.offers.offered_early,
            "rod_published": self.published,
            "rod_rate_hz": rate,
            "rod_solve_mean_us": solve_mean,
            "rod_solve_max_us": solve_max,
            "rod_latency_mean_us": latency_mean,
            "rod_latency_max_us": latency_max,
            "rod_worker_errors": self.worker_errors,
            "corrected_published": self.corrected,
            "corrected_stale": self.corrected_stale,
            "corrected_implausible": self.corrected_implausible,
            "rod_behind": bool(self.worker.ready and self.published > 0 and rate < BEHIND * 1e9 / self.period_ns),
        }
        with self._lock:
            radius, last, largest = (self.continuation.radius, self.continuation.last_error,
                                     self.continuation.largest_error)
        values.update({f"corrected_{how}": n for how, n in self.served.items()})
        values.update({"rod_trusted_radius_n": radius if np.isfinite(radius) else -1.0,
                       "rod_continuation_error_last_mn": last * 1e3 if np.isfinite(last) else -1.0,
                       "rod_continuation_error_max_mn": largest * 1e3})
        for reason, n in self.failed.items():
            values[f"rod_failed/{reason}"] = n
        for flag, n in self.flagged.items():
            values[f"rod_flagged/{flag}"] = n
        return values
