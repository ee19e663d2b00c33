"""The rod's wrench beside the constant-curvature stream (issue 14), in a worker process.

One rod estimate (shooting on the tendon-lumped Cosserat rod, compiled,
warm-started from the previous sample) takes a few milliseconds: too long
for the 1 kHz input loop of the estimator, and numba holds the GIL while it
integrates. :class:`RodWorker` therefore runs it in a child process started
by the node, the package's one kind of child
(:class:`contwrench_ros.core.pool.ChildPool`, a spawned
``concurrent.futures`` pool of one process), and keeps at most one sample in
flight: the node offers a sample when the worker is idle and ``1 / rate``
has passed since the last offer, and reads the result when it comes. The
child keeps the robot, the options and the warm start of the previous
sample between tasks; a task's arguments and answer are plain numbers.

The answer to a job is the rod's wrench of that sample (``ok``) or the
reason it has none (not converged, implausible, rejected input). A failed
sample makes the next start cold. ``dW = W_rod - W_cc`` of the same
sample is what the node adds to its 1 kHz stream (docs/wrench_estimator.md,
*Rod wrench*); with it come the rod's chi and its sensitivity
G = dW/d[tau, psi] at the sample, from which the node continues the rod's
answer to every sample in between (:mod:`contwrench_ros.online.rod_continuation`).
:meth:`RodWorker.set_limits` changes ``max_force``/``max_torque`` while it runs.

No rclpy here: the node (:mod:`contwrench_ros.nodes.wrench_estimator`)
publishes what this returns.
"""
from __future__ import annotations

import concurrent.futures as cf
import math
import threading
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from contwrench_ros.core.pool import ChildPool
from contwrench_ros.core.robot import Robot, robot_from_dict, robot_to_dict
from contwrench_ros.estimation.estimator import DEFAULT_MAX_CHI, amplification_rule
from contwrench_ros.models import get_model
from contwrench_ros.online.pairing import wrench_is_plausible
from contwrench_ros.online.rod_continuation import tilts

__all__ = ["ONLINE_STEPS", "ONLINE_STEP_TOL", "ROD_MODEL", "RodResult", "RodWorker", "RodWorkerError", "WarmChain",
           "correction"]

ROD_MODEL = "cosserat"
# RK4 steps per segment online, and the solver's convergence rule (inverse.solve_inverse's step_tol,
# STEP_TOL = 1e-10 offline): an answer that comes sooner is a nearer anchor for the 1 kHz continuation, and
# these cost the answer far less than the continuation's own error (issue 25; docs/performance.md)
ONLINE_STEPS = 16
ONLINE_STEP_TOL = 1e-6


class RodWorkerError(RuntimeError):
    """The worker process could not be started or stopped answering."""


@dataclass(frozen=True)
class RodResult:
    """The rod's answer for one offered sample (stamps in ns, the sample's own)."""

    stamp: int
    ok: bool
    wrench: np.ndarray  # (6,) the rod's estimate; zeros when not ok
    cc_wrench: np.ndarray  # (6,) the constant-curvature estimate of the same sample, as offered
    reason: str  # '' when ok
    solve_s: float  # the worker's time for this sample
    offered_wall_ns: int  # when it was offered (time.time_ns of this process)
    # issue 25: the sample as offered and the rod's sensitivity there (None when not sent or not ok)
    psi: np.ndarray | None = None
    tau: np.ndarray | None = None
    sensitivity: np.ndarray | None = None  # (6, 3n + 2n) dW/d[tau, psi] (models/cosserat/sensitivity.py)
    chi: float = math.nan  # the rod's chi (23) of this sample


def correction(result: RodResult) -> np.ndarray:
    """dW = W_rod - W_cc of one sample: what the rod model changes in the CC estimate."""
    return result.wrench - result.cc_wrench


class RodWorker:
    """A child process that estimates the wrench with the rod, one sample at a time.

    ``options`` are those of the estimator (prior, direction, tool_offset,
    rcond, max_chi: an answer whose chi exceeds it is rejected, as the node's own); ``max_force``/``max_torque`` bound what counts as a wrench
    (beyond them the answer is ``implausible``, as for the node's own).
    """

    def __init__(self, robot: Robot, *, prior: str = "min_norm", direction: Sequence[float] | None = None,
                 tool_offset: Sequence[float] | None = None, rcond: float = 1e-6,
                 max_force: float = math.inf, max_torque: float = math.inf,
                 steps: int = ONLINE_STEPS, max_chi: float = DEFAULT_MAX_CHI) -> None:
        self.spec = {"robot": robot_to_dict(robot.replace(model=ROD_MODEL)), "prior": prior,
                     "direction": None if direction is None else [float(v) for v in direction],
                     "tool_offset": None if tool_offset is None else [float(v) for v in tool_offset],
                     "rcond": float(rcond), "max_force": float(max_force), "max_torque": float(max_torque),
                     "steps": int(steps), "max_chi": float(max_chi)}
        self.proc: ChildPool | None = None  # the pool of the one child process
        self.ready = False
        self.start_s: float | None = None  # start-up (imports, compile, warm-up) as the worker measured it
        self._ready: cf.Future | None = None
        # (stamp, W_cc, offered wall ns, job future, psi, tau)
        self._in_flight: tuple[int, np.ndarray, int, cf.Future, np.ndarray, np.ndarray] | None = None
        self._dead: str | None = None
        self._offered = threading.Event()  # set by offer(): a poll waiting for nothing goes on to the answer

    # ------------------------------------------------------------------ parent side
    def start(self) -> None:
        """Start the worker (returns at once; :attr:`ready` once it has compiled and warmed up)."""
        try:
            self.proc = ChildPool(1, retries=0, initializer=_start, initargs=(self.spec,))
            self._ready = self.proc.submit(_warm_up)
        except (OSError, RuntimeError) as exc:
            raise RodWorkerError(f"could not start the rod worker: {exc}") from exc

    @property
    def busy(self) -> bool:
        """A sample is in flight."""
        return self._in_flight is not None

    @property
    def alive(self) -> bool:
        return self.proc is not None and self._dead is None and not self.proc.broken

    def offer(self, stamp: int, psi: np.ndarray, tau: np.ndarray, cc_wrench: np.ndarray,
              sliding: np.ndarray | None = None) -> bool:
        """Send one sample (with its backbones' sliding directions (3n,), issue 28) if the worker is ready
        and idle; False if it was not taken."""
        if not self.ready or self.busy or not self.alive:
            return False
        job = {"stamp": int(stamp), "psi": np.asarray(psi, float).tolist(), "tau": np.asarray(tau, float).tolist(),
               "limits": [self.spec["max_force"], self.spec["max_torque"]]}
        if sliding is not None:
            job["sliding"] = [int(v) for v in np.asarray(sliding).reshape(-1)]
        try:
            future = self.proc.submit(_solve, job)
        except RuntimeError as exc:
            raise RodWorkerError(f"the rod worker stopped taking samples: {exc}") from exc
        self._in_flight = (int(stamp), np.array(cc_wrench, float), time.time_ns(), future,
                           np.array(psi, float), np.array(tau, float))
        self._offered.set()
        return True

    def poll(self, timeout: float) -> RodResult | None:
        """The answer to the sample in flight, if it comes within ``timeout`` s (else None).

        Also takes the worker's ready answer. Raises :class:`RodWorkerError`
        when the worker has exited.
        """
        if self.proc is None:
            raise RodWorkerError("the rod worker is not running")
        waiting = self._ready if not self.ready else (self._in_flight[3] if self._in_flight else None)
        if waiting is None:  # idle: until a sample is offered (then its answer), at most ``timeout``
            if not self.alive:
                raise RodWorkerError(f"the rod worker exited ({self._dead or 'its process died'})")
            started = time.monotonic()
            self._offered.wait(timeout)  # cleared when that sample's answer is taken, below
            in_flight = self._in_flight
            if in_flight is None:
                return None
            waiting, timeout = in_flight[3], max(0.0, timeout - (time.monotonic() - started))
        done, _ = cf.wait([waiting], timeout=timeout)
        if not done:
            return None
        try:
            answer = waiting.result()
        except Exception as exc:  # noqa: BLE001 - the child died or failed: the node counts it
            self._dead = f"{type(exc).__name__}: {exc}"
            self._in_flight = None
            raise RodWorkerError(f"the rod worker exited ({self._dead})") from None
        if not self.ready:
            self.ready, self.start_s = True, float(answer)
            return None
        stamp, cc, offered, _, psi, tau = self._in_flight
        self._offered.clear()  # this sample's offer is answered (before the next offer can come)
        self._in_flight = None
        wrench = np.array(answer["wrench"], float)
        ok, reason = bool(answer["ok"]), str(answer["reason"])
        if ok and not wrench_is_plausible(wrench, self.spec["max_force"], self.spec["max_torque"]):
            ok, reason = False, _implausible(wrench)  # the limits may have changed since the worker answered
        sens = answer.get("sensitivity")
        sens = np.array(sens, float) if ok and sens is not None else None
        if not ok:
            wrench = np.zeros(6)
        return RodResult(stamp=int(answer["stamp"]), ok=ok, wrench=wrench, cc_wrench=cc, reason=reason,
                         solve_s=float(answer["solve_s"]), offered_wall_ns=offered, psi=psi, tau=tau,
                         sensitivity=sens, chi=float(answer.get("chi", math.nan)))

    def set_limits(self, max_force: float, max_torque: float) -> None:
        """New ``max_force``/``max_torque`` (a live parameter change): sent with the next sample."""
        self.spec["max_force"], self.spec["max_torque"] = float(max_force), float(max_torque)

    def stop(self, timeout: float = 2.0) -> None:
        """End the worker (a sample in flight is dropped)."""
        pool, self.proc = self.proc, None
        if pool is not None:
            pool.shutdown(cancel=True)


def _implausible(wrench: np.ndarray) -> str:
    return f"implausible: |f| = {np.linalg.norm(wrench[:3]):.3g} N, |m| = {np.linalg.norm(wrench[3:]):.3g} N m"


# ---------------------------------------------------------------------- worker side
def _answer(model, robot: Robot, spec: dict, job: dict, warm):
    """(answer dict, next warm start) for one job."""
    started = time.perf_counter()
    psi = np.asarray(job["psi"], float).reshape(1, -1)
    tau = np.asarray(job["tau"], float).reshape(1, -1)
    # the sliding directions go to a rod that models friction (capability 'friction'); another ignores them
    more = {"sliding": np.asarray(job["sliding"], float).reshape(1, -1)} \
        if job.get("sliding") is not None and model.provides("friction") else {}
    try:
        est = model.estimate(robot, psi, tau, prior=spec["prior"], direction=spec["direction"],
                             tool_offset=spec["tool_offset"], rcond=spec["rcond"], warm_start=warm,
                             steps=spec["steps"], step_tol=ONLINE_STEP_TOL, **more)
        est = amplification_rule(est, robot, psi, spec.get("max_chi", DEFAULT_MAX_CHI), spec["rcond"])  # issue 23
        wrench = np.asarray(est.wrench, float).reshape(-1, 6)[0]
        ok, reason = bool(np.asarray(est.valid).reshape(-1)[0]), str(np.asarray(est.reason).reshape(-1)[0])
    except (ValueError, ArithmeticError) as exc:  # bad input: said, the worker goes on
        wrench, ok, reason, est = np.zeros(6), False, f"rejected: {exc}", None
    if ok and not np.isfinite(wrench).all():
        ok, reason = False, "non-finite estimate"
    if ok and not wrench_is_plausible(wrench, spec["max_force"], spec["max_torque"]):
        ok, reason = False, _implausible(wrench)
    if not ok:
        wrench = np.zeros(6)
    answer = {"stamp": job["stamp"], "ok": ok, "wrench": wrench.tolist(), "reason": "" if ok else reason,
              "solve_s": time.perf_counter() - started}
    if ok:  # issue 25: chi and G = dW/d[tau, psi] at the sample
        G = np.asarray(getattr(est, "wrench_sensitivity", None) if est is not None else None, float)
        answer["chi"] = float(np.asarray(est.chi).reshape(-1)[0])
        if G.shape[-2:] == (6, robot.n_joints + robot.n_config) and np.isfinite(G).all():
            answer["sensitivity"] = G.reshape(6, -1).tolist()
    return answer, (est if ok else None)  # a failed sample: the next starts cold


_state: dict = {}  # the child's robot, options, model and warm start


def _start(spec: dict) -> None:
    """The child's initializer: the robot and the options of every job."""
    _state.update(started=time.perf_counter(), spec=spec, model=get_model(ROD_MODEL), chain=WarmChain(),
                  robot=robot_from_dict(spec["robot"], source="robot sent to the rod worker"))


def _warm_up() -> float:
    """Compile (or load from numba's cache) the fast path on a bent, unloaded pose; the start-up in s."""
    robot = _state["robot"]
    warm_psi = np.tile([1.2, 0.3], robot.n_segments)
    warm_tau = get_model("constant_curvature").joint_forces_for_wrench(robot, warm_psi, np.zeros(6))
    _answer(_state["model"], robot, _state["spec"], {"stamp": 0, "psi": warm_psi.tolist(),
                                                    "tau": np.asarray(warm_tau, float).reshape(-1).tolist()}, None)
    return time.perf_counter() - _state["started"]


def _solve(job: dict) -> dict:
    """One sample in the child, warm-started along the worker's chain of answers (:class:`WarmChain`)."""
    if "limits" in job:  # the parent's max_force / max_torque, live
        _state["spec"]["max_force"], _state["spec"]["max_torque"] = (float(v) for v in job["limits"])
    chain = _state.setdefault("chain", WarmChain())
    answer, est = _answer(_state["model"], _state["robot"], _state["spec"], job, chain.start(job["tau"], job["psi"]))
    chain.record(job["tau"], job["psi"], est)
    return answer


class WarmChain:
    """The warm start of a worker's next sample: its last answer's solution, predicted along the branch
    from its last two (``models.cosserat.starts.secant_start``, as a stream of ``MODEL.estimate`` does),
    with the last answer's sensitivities for the first chord steps; None (cold) after a failed sample."""

    def __init__(self) -> None:
        self._last = None  # the last estimate that succeeded
        self._history: list[tuple[np.ndarray, np.ndarray]] = []  # (measured values, base wrench), at most 2

    def start(self, tau, psi):
        """The ``warm_start`` for a sample (tau, psi): None, the last estimate, or a predicted start."""
        from contwrench_ros.models.cosserat.starts import secant_start  # the child's (the parent needs no rod)

        x = _measured(tau, psi)
        if self._last is None or len(self._history) < 2 or x.shape != self._history[1][0].shape:
            return self._last
        (x0, b0), (x1, b1) = self._history
        return _PredictedStart(secant_start(b1[None], b0[None], x[None], x1[None], x0[None]),
                               getattr(self._last, "rod_sensitivity", None))

    def record(self, tau, psi, est) -> None:
        """The sample's estimate (None: it failed, the next starts cold and the predictor afresh)."""
        self._last = est
        if est is None:
            self._history.clear()
            return
        self._history.append((_measured(tau, psi), np.asarray(est.base_wrench, float).reshape(6)))
        del self._history[:-2]


def _measured(tau, psi) -> np.ndarray:
    """[tau, w]: the tilts w, not psi, whose bending directions wrap by 2 pi (and swing near straight)."""
    return np.concatenate([np.asarray(tau, float).reshape(-1), tilts(psi)])


class _PredictedStart:
    """A warm start at a predicted base wrench, with the previous solution's sensitivities (its chord)."""

    def __init__(self, base_wrench: np.ndarray, rod_sensitivity) -> None:
        self.base_wrench, self.rod_sensitivity = base_wrench, rod_sensitivity
