"""The ``wrench_estimator`` node's input loop without rclpy: pairing, staying current, publish decisions.

:class:`EstimatorCore` holds what the node decides per pass of its input
loop: which queued samples are still worth answering (issue 19,
:mod:`contwrench_ros.online.staying_current`), which configuration each
joint-force sample is paired with (:mod:`contwrench_ros.online.pairing`),
the estimate W_s of (15)-(17) of Xu & Simaan 2010 and chi of (23), one
batched call from :data:`BATCH_MIN_SAMPLES` samples on, the plausibility
and age checks, tare and filter, and the counts the diagnostics report. The
node gives it an :class:`EstimatorOutputs` (publishers, logging, the
estimate with its covariance) and serialized messages with a deserializer,
so that all of this is tested without DDS (test/online/test_estimator_core.py).
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Protocol

import numpy as np

from contwrench_ros.core.names import MessageError, NameOrder
from contwrench_ros.core.robot import Robot
from contwrench_ros.estimation.estimator import estimate_from_joint_values, friction_ignored, path_joint_values
from contwrench_ros.models.base import Model
from contwrench_ros.models.constant_curvature.kinematics import (
    configuration_from_joint_values as cc_configuration_from_joint_values, joint_values as cc_joint_values)
from contwrench_ros.online.cdr import JointSample, JointStateReader
from contwrench_ros.online.estimator_settings import EstimatorSettings
from contwrench_ros.online.meters import DurationStats, RateMeter
from contwrench_ros.online.input_rate import StampRate, raw_header_stamp_ns as header_stamp_ns
from contwrench_ros.online.pairing import (ACCEPTED, TIME_JUMP, LowPassFilter, Pairing, ReasonCounter,
                                           TareAverager, wrench_is_plausible)
from contwrench_ros.estimation.sliding import SlidingTracker, line_stretch, unknown_rows
from contwrench_ros.online.staying_current import OverloadMonitor, SampleCost, select_current

# Magnitudes beyond these in an input message are rejected as 'out_of_range'.
MAX_JOINT_FORCE = 1.0e4       # N
MAX_JOINT_VALUE = 1.0         # m
MAX_CONFIGURATION = 100.0     # rad
INPUT_QUEUE_DEPTH = 1000      # samples each input reader keeps (1 s at 1 kHz) until the loop takes them
#: From this many samples in one pass on, one batched estimate_wrench call is cheaper than
#: single-sample calls (docs/performance.md, bench/bench_core.py).
BATCH_MIN_SAMPLES = 12
SKIP_REASONS = ('backlog', 'behind', 'expired')  # see current_joint_forces and publish_estimate
INPUT_RATE_WINDOW = 250_000_000  # ns of stamps over which the joint-force rate is measured (marker_max_input_rate)
#: A stamp-based age outside [0, this) means the stamps are not on this node's clock
#: (a bag played without restamping, an unsynchronized machine): then reception only.
MAX_PLAUSIBLE_STAMP_AGE_NS = 1_000_000_000


class EstimatorOutputs(Protocol):
    """What the core needs from its node: the estimate, the publishers and the log."""

    def estimate(self, psi: np.ndarray, tau: np.ndarray, **options) -> tuple[Any, Any]:
        """(estimate of estimate_wrench, covariance or None) of one sample or a stack."""

    def publish_wrench(self, stamp: int, wrench: np.ndarray, covariance: Any, received: int,
                       psi: np.ndarray, tau: np.ndarray | None, raw: np.ndarray) -> None:
        """The latency-critical output: ``wrench`` and, right after it, its companions (the covariance,
        the rod's answer continued to this sample's state (psi, tau) from the raw estimate)."""

    def publish_secondary(self, stamp: int, filtered: np.ndarray, chi: float) -> None:
        """``wrench_filtered`` and ``performance_index``."""

    def markers_due(self, now: int) -> bool:
        """True when a robot_markers message is due now."""

    def offer_rod(self, stamp: int, psi: np.ndarray, tau: np.ndarray, raw: np.ndarray, now: int,
                  sliding: np.ndarray | None = None) -> None:
        """The newest published sample of a pass, for the rod worker (with its sliding directions)."""

    def tare_done(self, offset: np.ndarray) -> None:
        """A tare finished: publish and log its offset."""

    def rejected(self, reason: str, count: int, detail: str) -> None:
        """An input was rejected (already counted): a throttled warning."""

    def skipped(self, reason: str, n: int, total: int, detail: str) -> None:
        """``n`` samples were skipped as too old (already counted): a throttled warning."""

    def time_jumped(self, topic: str) -> None:
        """A stamp jumped backwards on ``topic``; buffer and filter were reset."""


def age_origin(raw: bytes, received: int, now: int, offset: int) -> int:
    """Wall-clock ns the age of a serialized joint-force sample counts from.

    Its header stamp counts when it is on the node's clock (0 to 1 s before
    ``now``, node clock; ``offset`` = wall clock - node clock) and older than
    the reception ``received`` (wall clock).
    """
    stamp = header_stamp_ns(raw)
    if stamp is None:
        return received
    stamp_age = now - stamp
    if 0 <= stamp_age < MAX_PLAUSIBLE_STAMP_AGE_NS:
        return min(received, now - stamp_age + offset)  # the stamp on the wall clock
    return received


class EstimatorMeters:
    """Rates and durations the diagnostics report (reset when read)."""

    def __init__(self, now: int) -> None:
        self.joint_forces = RateMeter(now)
        self.configurations = RateMeter(now)
        self.wrenches = RateMeter(now)
        self.callback_time = DurationStats()  # estimate and publish, per sample
        self.output_age = DurationStats()  # reception to publication of each wrench (the node adds)


class EstimatorCore:
    """The input loop's state and decisions; see the module docstring."""

    def __init__(self, robot: Robot, model: Model, settings: EstimatorSettings, outputs: EstimatorOutputs,
                 deserialize: Callable[[bytes], Any], now: int) -> None:
        self.robot, self.model, self.settings, self.out = robot, model, settings, outputs
        self.deserialize = deserialize  # for what the CDR readers do not recognise (online/cdr.py)
        self._joint_force_reader, self._configuration_reader = JointStateReader(), JointStateReader()
        s = settings
        self.options = s.estimate_options
        self.tau_order = NameOrder(s.joint_names, 'joint_forces', MAX_JOINT_FORCE)
        self.q_order = NameOrder(s.joint_names, 'joint_forces', MAX_JOINT_VALUE)
        self.psi_order = NameOrder(s.configuration_names, 'configuration', MAX_CONFIGURATION)
        self.pairing = Pairing(s.max_time_difference, s.configuration_timeout, s.time_jump_threshold)
        self.filter = LowPassFilter(s.filter_cutoff)
        self.tare = TareAverager()
        self.rejections = ReasonCounter()
        self.skips = ReasonCounter()  # joint-force samples not answered: too old (max_output_age)
        self.sample_cost = SampleCost(BATCH_MIN_SAMPLES)  # answering one sample [ns], measured as it runs
        self.load = OverloadMonitor()  # whether the input loop is overloaded (shorter passes)
        self.pending: list = []  # (joint-force message, received ns, arrival ns) waiting for its configuration
        # A joint-force sample waiting for a configuration at least as new: (stamp ns, tau, received)
        self.held: tuple[int, np.ndarray, int] | None = None
        self.marker_job: tuple | None = None  # (stamp, psi, wrench) for the marker thread
        self.configurations_skipped = self.batched_estimates = self.largest_batch = 0
        self.published = self.markers_paused = 0
        self.held_since = 0  # node ns when held: released after configuration_timeout at most
        self._input_rate = StampRate(INPUT_RATE_WINDOW)  # by the samples' header stamps (online/input_rate.py)
        self.input_rate_hz = 0.0  # joint forces per second of stamps over the last window
        self.meters = EstimatorMeters(now)
        self.rejected_at_last_report = 0
        self.last_chi: float | None = None
        self.last_rank: int | None = None
        self.last_cond: float | None = None
        self.last_residual: float | None = None
        # issue 28: each backbone's sliding direction from the history of q, while friction matters (mu > 0)
        self.sliding = (SlidingTracker(robot.n_joints, s.sliding_threshold, s.sliding_path_threshold)
                        if robot.friction_coefficient > 0.0 else None)
        self.sliding_unknown = 0  # estimated samples with a backbone whose direction is still unknown
        self._compliant = robot.has_actuation_compliance  # (a numpy reduction per call) path q = q - c tau
        self.friction_note = friction_ignored(robot, model)  # '' or: this model ignores mu (diagnostics)

    # ------------------------------------------------------------------ live parameters
    def set_live(self, name: str, value) -> None:
        """Apply a live parameter (the schema's ``live`` ones)."""
        s = self.settings
        if name == 'filter_cutoff':
            self.filter.cutoff = value
        elif name == 'chi_warning_threshold':
            s.chi_warning_threshold = value
        elif name == 'max_wrench_force':
            s.max_force = value
        elif name == 'max_wrench_torque':
            s.max_torque = value
        elif name == 'tare_samples':
            s.tare_samples = int(value)

    # ------------------------------------------------------------------ counting
    def reject(self, reason: str, detail: str) -> None:
        self.out.rejected(reason, self.rejections.count(reason), detail)

    def skip(self, reason: str, n: int, detail: str) -> None:
        self.out.skipped(reason, n, self.skips.count(reason, n), detail)

    def _time_jump(self, topic: str) -> None:
        self.filter.reset()
        self.out.time_jumped(topic)

    # ------------------------------------------------------------------ what to deserialize
    def current_configurations(self, items: list, wall: int) -> list:
        """The configurations of ``items`` (serialized, received ns) worth deserializing.

        With a bound on the output age, configurations received more than
        ``max_output_age + max_time_difference`` ago cannot be paired with a
        joint-force sample that will still be published: they are skipped
        (counted), except the newest, so that pairing always has one.
        """
        max_age, hold = self.settings.max_age_ns, self.settings.hold_ns
        if max_age and len(items) > 1:
            cutoff = wall - max_age - hold
            kept = [item for item in items[:-1] if item[1] >= cutoff]
            self.configurations_skipped += len(items) - 1 - len(kept)
            kept.append(items[-1])
            items = kept
        read = self._configuration_reader.read
        return [read(raw) or JointSample.of(self.deserialize(raw)) for raw, _ in items]

    def current_joint_forces(self, items: list, now: int, wall: int) -> list:
        """(message, age origin ns) of the joint forces of ``items`` not yet too old to answer."""
        if not items:
            return []
        for raw, _ in items:
            self._input_rate.add(header_stamp_ns(raw))
        self.input_rate_hz = self._input_rate.rate_hz
        s = self.settings
        if s.age_from_stamp:  # the origin of the age in wall-clock ns: the older of the two
            offset = wall - now  # node clock -> wall clock
            items = [(raw, age_origin(raw, received, now, offset)) for raw, received in items]
        if s.max_age_ns:  # which to answer: contwrench_ros.online.staying_current
            chosen = select_current([origin for _, origin in items], wall, s.max_age_ns,
                                    self.sample_cost, self.load.budget(s.max_age_ns))
            if chosen.backlog:
                self.skip('backlog', chosen.backlog, f'older than max_output_age = {s.max_age_ns / 1e9:g} s '
                          'when the input loop could take them')
            if chosen.behind:
                self.skip('behind', chosen.behind, 'newer samples were answered instead: they would have '
                          "been published older than max_output_age, or after this pass's time budget")
            items = [items[i] for i in chosen.kept]
        read = self._joint_force_reader.read
        return [(read(raw) or JointSample.of(self.deserialize(raw)), origin) for raw, origin in items]

    def ready_joint_forces(self, joint_forces: list, now: int) -> list:
        """The (joint-force sample, received ns) whose configuration has been taken, oldest first.

        Joint forces taken after the configurations of the same pass can be newer
        than every configuration taken (a thread delayed between the two takes):
        such samples wait for the next pass, for at most ``max_time_difference``
        (node clock), instead of being paired with an older configuration.
        """
        if self.settings.from_joint_positions:
            return joint_forces
        self.pending.extend((msg, received, now) for msg, received in joint_forces)
        newest = self.pairing.buffer.newest_stamp_ns
        hold = self.settings.hold_ns
        ready = 0
        for msg, _, arrived in self.pending:  # stamps increase, so the ready ones are a prefix
            if not ((newest is not None and msg.stamp_ns <= newest)
                    or now - arrived > hold or len(self.pending) - ready > INPUT_QUEUE_DEPTH):
                break
            ready += 1
        out = [(msg, received) for msg, received, _ in self.pending[:ready]]
        del self.pending[:ready]
        return out

    # ------------------------------------------------------------------ one pass
    def answer(self, configurations: list, joint_forces: list, now: int, wall: int) -> int:
        """Answer one pass of serialized (raw, received ns) inputs (configurations first).

        ``now`` is the node clock, ``wall`` the clock of the reception times.
        Returns the number of joint-force samples estimated.
        """
        m = self.meters
        for _ in configurations:
            m.configurations.tick(now)
        for _ in joint_forces:
            m.joint_forces.tick(now)
        for msg in self.current_configurations(configurations, wall):
            self.on_configuration(msg, now)
        ready = self.ready_joint_forces(self.current_joint_forces(joint_forces, now, wall), now)
        if ready:
            started, cpu_started = time.perf_counter_ns(), time.thread_time_ns()
            self.on_joint_forces(ready, now)
            m.callback_time.add((time.perf_counter_ns() - started) // len(ready))
            # the work of answering one sample, for 'behind' (thread CPU time)
            self.sample_cost.add(time.thread_time_ns() - cpu_started, len(ready))
        return len(ready)

    def on_configuration(self, msg, now: int) -> None:
        try:
            psi = self.psi_order.values(msg.name, msg.position, 'position')
        except MessageError as exc:
            self.reject(exc.reason, exc.detail)
            return
        stamp = msg.stamp_ns
        verdict = self.pairing.add_configuration(stamp, psi, now)
        if verdict == TIME_JUMP:
            self._time_jump('configuration')
        elif verdict != ACCEPTED:
            self.reject(verdict, f'configuration stamp {stamp} ns')
        if self.held is not None and (not self.pairing.should_wait(self.held[0])
                                      or not self.pairing.hold_remaining_ns(self.held_since, now)):
            self.release_held(now)

    def release_expired_hold(self, now: int, wait: float) -> float:
        """Release a held sample whose hold ran out (``configuration_timeout``); seconds to wait for input."""
        if self.held is None:
            return wait
        left = self.pairing.hold_remaining_ns(self.held_since, now)
        if not left:
            self.release_held(now)
            return wait
        return min(wait, left / 1e9)

    def release_held(self, now: int) -> None:
        """Estimate the held sample with what there is (no nearer configuration came)."""
        job = self._take_held(now)
        if job is not None:
            self.estimate_jobs([job], now)

    def _take_held(self, now: int) -> tuple | None:
        stamp, tau, received = self.held
        self.held = None
        return self._paired_job(stamp, tau, received, now)

    def on_joint_forces(self, items: list, now: int) -> None:
        """Check and pair the (message, received ns) of one pass, then estimate them together."""
        jobs: list = []
        for msg, received in items:
            self._prepare(msg, received, now, jobs)
        self.estimate_jobs(jobs, now)

    def _prepare(self, msg, received: int, now: int, jobs: list) -> None:
        """Append the (stamp, psi, tau, received) of one joint-force sample to ``jobs``, if usable."""
        if self.held is not None:  # no nearer configuration came: use what there is
            job = self._take_held(now)
            if job is not None:
                jobs.append(job)
        from_q = self.settings.from_joint_positions
        try:
            tau = self.tau_order.values(msg.name, msg.effort, 'effort')
            if from_q:
                q = self.q_order.values(msg.name, msg.position, 'position')
        except MessageError as exc:
            self.reject(exc.reason, exc.detail)
            return
        stamp = msg.stamp_ns
        verdict = self.pairing.check_joint_forces(stamp)
        if verdict == TIME_JUMP:
            self._time_jump('joint_forces')
        elif verdict != ACCEPTED:
            self.reject(verdict, f'joint_forces stamp {stamp} ns')
            return
        if from_q:  # psi from q for the whole pass in estimate_jobs
            jobs.append((stamp, q, tau, received))
        elif self.pairing.should_wait(stamp):
            self.held, self.held_since = (stamp, tau, received), now
        else:
            job = self._paired_job(stamp, tau, received, now)
            if job is not None:
                jobs.append(job)

    def _paired_job(self, stamp: int, tau: np.ndarray, received: int, now: int) -> tuple | None:
        paired = self.pairing.pair(stamp, now)
        if not paired.ok:
            self.reject(paired.reason, f'no usable configuration for joint_forces stamped {stamp} ns')
            return None
        return (stamp, paired.psi, tau, received)

    def estimate_jobs(self, jobs: list, now: int) -> None:
        """Estimate W_s (16)/(17) and chi (23) of ``jobs`` and publish them in order.

        From :data:`BATCH_MIN_SAMPLES` samples on, one vectorized
        ``estimate_wrench`` call over the (N, 2n) and (N, 3n) stacks costs less
        than N single-sample calls; below that each sample is estimated and
        published before the next, so the first wrench leaves earliest.
        """
        if not jobs:
            return
        if self.settings.rod_from_q:
            self._estimate_rod_from_q(jobs, now)
            return
        sliding = self._sliding(jobs)
        if self.settings.from_joint_positions and len(jobs) == 1:  # psi from q (closed form), one sample
            stamp, q, tau, received = jobs[0]
            path = path_joint_values(self.robot, q, tau) if self._compliant else q  # q: a float array
            jobs = [(stamp, self.model.configuration_from_joint_values(self.robot, path), tau, received)]
        elif self.settings.from_joint_positions:  # jobs carry q: psi of all at once
            Q = path_joint_values(self.robot, np.array([job[1] for job in jobs]), np.array([job[2] for job in jobs]))
            psis = self.model.configuration_from_joint_values(self.robot, Q)
            jobs = [(stamp, psi, tau, received) for (stamp, _, tau, received), psi in zip(jobs, psis)]
        newest = None  # the newest published job and its raw wrench, for the rod (issue 14)
        more = {} if sliding is None else {'sliding': sliding}
        if len(jobs) >= BATCH_MIN_SAMPLES:
            est, cov = self.out.estimate(np.array([job[1] for job in jobs]),
                                         np.array([job[2] for job in jobs]), **self.options, **more)
            self.batched_estimates += 1
            self.largest_batch = max(self.largest_batch, len(jobs))
            for k, (stamp, psi, tau, received) in enumerate(jobs):
                if self.publish_estimate(stamp, psi, received, est.wrench[k], est.chi[k], est.rank[k],
                                         est.cond[k], est.residual[k], est.valid[k], est.reason[k], now,
                                         None if cov is None else cov[k], tau):
                    newest = (stamp, psi, tau, est.wrench[k], k)
        else:
            for k, (stamp, psi, tau, received) in enumerate(jobs):
                est, cov = self.out.estimate(psi, tau, **self.options,
                                             **({} if sliding is None else {'sliding': sliding[k]}))
                if self.publish_estimate(stamp, psi, received, est.wrench, est.chi, est.rank, est.cond,
                                         est.residual, est.valid, est.reason, now, cov, tau):
                    newest = (stamp, psi, tau, est.wrench, k)
        if newest is not None:
            more = {} if sliding is None else {'sliding': sliding[newest[4]]}
            self.out.offer_rod(*newest[:4], now, **more)

    def _sliding(self, jobs: list) -> np.ndarray | None:
        """The sliding directions (N, 3n) of the jobs (stamp, psi or q, tau, received), in order (issue 28).

        From the two channels of :mod:`contwrench_ros.estimation.sliding`:
        the measured q through the encoder's dead band and the lines'
        stretch c tau (the actuation compliance), or q(psi) of constant
        curvature with a configuration topic (no stretch). None when friction
        does not matter (mu = 0).
        """
        if self.sliding is None:
            return None
        X, tau = np.array([job[1] for job in jobs]), np.array([job[2] for job in jobs])
        if self.settings.from_joint_positions:
            Q, stretch = X, line_stretch(self.robot, tau)
        else:
            with np.errstate(all='ignore'):
                Q, stretch = cc_joint_values(self.robot, X), np.zeros(X.shape[:-1] + (self.robot.n_joints,))
        tracker = self.sliding  # a few samples: plain floats per sample; more: the vectorized series
        signs = tracker.series(Q, stretch) if len(Q) > BATCH_MIN_SAMPLES else \
            np.array([tracker.update(q, c) for q, c in zip(Q, stretch)])
        self.sliding_unknown += int(unknown_rows(signs).sum())
        return signs

    def _estimate_rod_from_q(self, jobs: list, now: int) -> None:
        """The rod from (q, tau) (issue 27): one stream (warm starts), no covariance; the psi published
        beside it (markers) is the constant-curvature psi(q), a drawing aid."""
        Q, tau = np.array([job[1] for job in jobs]), np.array([job[2] for job in jobs])
        est = estimate_from_joint_values(self.robot, Q, tau, stream=True, sliding=self._sliding(jobs),
                                         **self.options)
        with np.errstate(all='ignore'):
            psis = cc_configuration_from_joint_values(self.robot, path_joint_values(self.robot, Q, tau))
        for k, (stamp, _, tau, received) in enumerate(jobs):
            self.publish_estimate(stamp, psis[k], received, est.wrench[k], est.chi[k], est.rank[k],
                                  est.cond[k], est.residual[k], est.valid[k], est.reason[k], now, None, tau)

    def publish_estimate(self, stamp: int, psi: np.ndarray, received: int, raw: np.ndarray, chi,
                         rank, cond, residual, valid, reason, now: int, cov=None, tau=None) -> bool:
        """Publish one estimate and its companions; False if it was rejected or skipped."""
        s = self.settings
        self.last_rank = int(rank)
        self.last_cond = float(cond)
        if not valid:
            self.reject('invalid_input', str(reason))
            return False
        if s.max_age_ns and time.time_ns() - received > s.max_age_ns:
            self.skip('expired', 1, f'estimated, but older than max_output_age = {s.max_age_ns / 1e9:g} s '
                      'by the time it could be published')
            return False
        chi = float(chi)
        if not (wrench_is_plausible(raw, s.max_force, s.max_torque) and math.isfinite(chi)):
            self.reject('implausible', f'estimate |f| = {np.linalg.norm(raw[:3]):.3g} N, '
                        f'|m| = {np.linalg.norm(raw[3:]):.3g} N m, chi = {chi:.3g} beyond '
                        'max_wrench_force / max_wrench_torque')
            return False
        wrench = self.tare.apply(raw)
        if not self.tare.zero and not wrench_is_plausible(wrench, s.max_force, s.max_torque):
            self.reject('implausible', 'tared estimate beyond max_wrench_force / max_wrench_torque')
            return False
        self.out.publish_wrench(stamp, wrench, cov, received, psi, tau, raw)  # the wrench first: the latency-critical output
        self.last_chi = chi
        self.last_residual = float(residual)
        self.out.publish_secondary(stamp, self.filter.update(stamp, wrench), chi)
        self.published += 1
        self.meters.wrenches.tick(now)
        if self.out.markers_due(now):  # built and published by the marker thread
            if s.marker_max_input_rate and self.input_rate_hz > s.marker_max_input_rate:
                self.markers_paused += 1  # the wrench first: no marker build beside a fast input
            else:
                self.marker_job = (stamp, psi, wrench)
        if self.tare.add(raw):
            self.out.tare_done(self.tare.offset)
        return True
