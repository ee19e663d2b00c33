"""The rod worker's answers carry chi and the sensitivity G (issue 25); its limits change live (issue 23)."""
from __future__ import annotations

import threading
import time

import numpy as np

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models.cosserat import MODEL
from contwrench_ros.online.rod_worker import RodWorker

ROBOT = load_preset()
TAU = np.array([-1.0, 0.5, 0.5, 0.3, -0.6, 0.3, -0.2, -0.2, 0.4])
APPLIED = np.array([0.25, -0.15, 0.1, 0.001, 0.0005, -0.001])


def _answer(worker: RodWorker, timeout: float = 120.0):
    waited = 0.0
    while waited < timeout:
        result = worker.poll(0.5)
        if result is not None:
            return result
        waited += 0.5
    raise AssertionError("the rod worker did not answer")


def test_worker_answers_with_the_sensitivity_and_takes_new_limits_while_running():
    rod = ROBOT.replace(model="cosserat")
    sol = MODEL.forward(rod, TAU, APPLIED, steps=128)
    psi = np.asarray(sol.psi, float)
    cc = estimate_wrench(ROBOT, psi, TAU).wrench
    worker = RodWorker(ROBOT, max_force=50.0, max_torque=5.0, steps=32)
    worker.start()
    try:
        waited = 0.0
        while not worker.ready and waited < 240.0:
            worker.poll(0.5)
            waited += 0.5
        assert worker.ready
        assert worker.offer(1, psi, TAU, cc)
        result = _answer(worker)
        assert result.ok
        same = MODEL.estimate(rod, psi, TAU, steps=32)
        # the worker warm-started nowhere (its warm-up pose is another): the same solve to its tolerance
        assert np.abs(result.sensitivity - same.wrench_sensitivity).max() <= 1e-6 * np.abs(same.wrench_sensitivity).max()
        assert abs(result.chi - same.chi) <= 1e-6 * same.chi
        assert np.array_equal(result.psi, psi) and np.array_equal(result.tau, TAU)
        worker.set_limits(0.1, 5.0)  # |f| of APPLIED is 0.31 N
        assert worker.offer(2, psi, TAU, cc)
        low = _answer(worker)
        assert not low.ok and low.reason.startswith("implausible") and low.sensitivity is None
        assert not low.wrench.any()
        worker.set_limits(50.0, 5.0)
        assert worker.offer(3, psi, TAU, cc)
        assert _answer(worker).ok
        # an idle poll wakes for a sample offered while it waits and returns its answer (it used to nap
        # 50 ms first and return nothing, so that the node's answers came at most 20 a second)
        got = []
        poller = threading.Thread(target=lambda: got.append(worker.poll(120.0)))
        poller.start()
        waited = time.monotonic()
        while not worker._offered._cond._waiters and time.monotonic() - waited < 60.0:  # the poll waits idle
            time.sleep(0.001)
        assert worker.offer(4, psi, TAU, cc)
        poller.join(180.0)
        assert len(got) == 1 and got[0] is not None and got[0].ok and got[0].stamp == 4
    finally:
        worker.stop()


def test_the_sliding_directions_go_to_a_rod_that_models_friction_only():
    """Issue 28: a job's sliding reaches ``estimate`` of a model with the capability 'friction' (a stand-in
    that records it and solves the rod without friction: the same answer as the rod given none)."""
    from contwrench_ros.models import get_model
    from contwrench_ros.models.cosserat import CosseratModel
    from contwrench_ros.online import rod_worker

    class StandIn(CosseratModel):  # the rod, recording the sliding it is given
        seen: list = []

        def forward(self, robot, tau, wrench=None, warm_start=None, *, sliding=None, **kw):
            return super().forward(robot, tau, wrench, warm_start, **kw)

        def estimate(self, robot, psi, tau, *args, sliding=None, **kw):
            self.seen.append(sliding)
            return super().estimate(robot, psi, tau, *args, **kw)

    robot = load_preset().replace(model="cosserat", friction_coefficient=0.08)
    psi = np.tile([1.2, 0.3], robot.n_segments)
    tau = get_model("constant_curvature").joint_forces_for_wrench(robot, psi, np.zeros(6))
    spec = {"prior": "min_norm", "direction": None, "tool_offset": None, "rcond": 1e-6, "max_force": 50.0,
            "max_torque": 5.0, "steps": 16}
    job = {"stamp": 1, "psi": psi.tolist(), "tau": np.asarray(tau).reshape(-1).tolist(),
           "sliding": [1, -1, 0] * robot.n_segments}
    stand_in = StandIn()
    assert stand_in.provides("friction")
    answer, _ = rod_worker._answer(stand_in, robot, spec, job, None)
    assert answer["ok"], answer["reason"]
    np.testing.assert_array_equal(np.asarray(stand_in.seen[-1]).reshape(-1), job["sliding"])
    plain, _ = rod_worker._answer(get_model("cosserat"), robot, spec, {**job, "sliding": None}, None)
    assert plain["ok"] == answer["ok"] and np.allclose(plain["wrench"], answer["wrench"], rtol=0, atol=1e-9)
