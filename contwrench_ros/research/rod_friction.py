"""Calibration of friction and actuation compliance from a recording with moves (issue 28; research floor).

Capstan friction in the spacer disks (cosserat.md, "What real robots add")
makes the joint forces that hold a pose depend on the way it was reached:
each backbone's force changes along its path by exp(-s mu Theta), s its
sliding direction (+1 while its path shortens, -1 while it lengthens, held
while it is still).  A recording with back-and-forth moves between poses
holds each pose from both sides; the band between the two sides shows mu.
The actuation lines stretch: the encoders read q = q_path + k tau, so the
path's length change, which sets the sliding direction, is
q - k tau (the corrected tau).  Neither k nor mu is known at the start, so
the fit alternates (at most ``passes`` times):

1. the sliding directions of every sample from the history of q and tau
   under the current description
   (:func:`contwrench_ros.estimation.sliding.path_sliding`, the rule the
   estimator applies: q through a dead band of ``threshold``, less the
   lines' stretch k tau, the sign of that path's last change above
   ``path_threshold``, held while still);
2. the holds: stretches of at least ``min_still`` samples in which no
   backbone's path changed by more than ``threshold``; one mean sample each
   (their directions are those of the move that led there);
3. :func:`contwrench_ros.research.rod_calibration.calibrate_rod` on the hold
   means with mu and k free (plus sections and load cells), until the
   directions no longer change.

The result carries ``friction_coefficient`` and ``actuation_compliance``;
:func:`recording_errors` judges a loaded recording the same way (directions
from the path history, errors at the loaded holds).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from contwrench_ros.core.robot import Robot
from contwrench_ros.research.rod_calibration import (RodCalibrationError, RodCalibrationResult, calibrate_rod,
                                                     wrench_errors)
from contwrench_ros.estimation.sliding import DEFAULT_PATH_THRESHOLD, path_sliding as _path_sliding

__all__ = ["FrictionCalibration", "path_sliding", "still_stretches", "calibrate_from_recording",
           "recording_errors", "RECORDING_THRESHOLD", "MIN_STILL"]

RECORDING_THRESHOLD = 3e-5   # m: six times 5 um of encoder noise
MIN_STILL = 5                # samples: a hold is at least this long


def path_sliding(robot: Robot, q, tau, threshold: float = RECORDING_THRESHOLD,
                 path_threshold: float = DEFAULT_PATH_THRESHOLD) -> np.ndarray:
    """:func:`contwrench_ros.estimation.sliding.path_sliding` with the recording's threshold as the
    encoder's dead band."""
    return _path_sliding(robot, q, tau, threshold, path_threshold)


def still_stretches(robot: Robot, q, tau, threshold: float = RECORDING_THRESHOLD,
                    min_still: int = MIN_STILL) -> list[np.ndarray]:
    """Index arrays of the holds of a recording: runs of >= ``min_still`` samples in which no backbone's
    path length moves more than ``threshold`` from the run's first sample."""
    q, tau = np.asarray(q, float), np.asarray(tau, float)
    path = robot.path_joint_values(q, robot.corrected_joint_forces(tau))
    runs, start = [], 0
    for k in range(1, path.shape[0] + 1):
        if k == path.shape[0] or np.abs(path[k] - path[start]).max() > threshold:
            if k - start >= min_still:
                runs.append(np.arange(start, k))
            start = k
    return runs


@dataclasses.dataclass(eq=False)
class FrictionCalibration:
    """Outcome of :func:`calibrate_from_recording`: the rod fit of the last pass and how it got there."""

    result: RodCalibrationResult
    holds: int
    passes: int
    changed_directions: list[int]   # per pass after the first: hold directions that turned


def _means(q, tau, wrench, sliding, runs):
    mean = lambda a: np.array([a[r].mean(axis=0) for r in runs])  # noqa: E731
    return mean(q), mean(tau), None if wrench is None else mean(wrench), np.array([sliding[r[-1]] for r in runs])


def calibrate_from_recording(robot: Robot, q, tau, wrench=None, *, threshold: float = RECORDING_THRESHOLD,
                             min_still: int = MIN_STILL, q_sigma: float = 5e-6, fit_friction: bool = True,
                             fit_compliance: bool = True, fit_torsion: bool = False, passes: int = 3,
                             max_holds: int | None = None, steps: int | None = None,
                             loss: str = "linear", path_threshold: float = DEFAULT_PATH_THRESHOLD
                             ) -> FrictionCalibration:
    """Fit the rod (sections, load cells) with mu and the actuation compliance to a time-ordered recording
    q, tau (N, 3n) (wrench (N, 6) or None: unloaded), alternating with its sliding directions (the module
    docstring).  ``threshold``: the holds' stillness and the encoder's dead band of the sliding rule;
    ``path_threshold``: the rule's path hysteresis.  ``max_holds``: at most this many holds, evenly spaced.
    RodCalibrationError as :func:`calibrate_rod`, or when the recording has fewer than 3 holds."""
    q, tau = np.asarray(q, float), np.asarray(tau, float)
    current, previous, changed = robot.replace(model="cosserat"), None, []
    result, used = None, 0
    for k in range(max(1, passes)):
        runs = still_stretches(current, q, tau, threshold, min_still)
        if max_holds is not None and len(runs) > max_holds:
            runs = [runs[i] for i in np.unique(np.linspace(0, len(runs) - 1, max_holds).round().astype(int))]
        if len(runs) < 3:
            raise RodCalibrationError(f"the recording has {len(runs)} holds of >= {min_still} still samples "
                                      f"(threshold {threshold:g} m); a fit needs >= 3")
        qm, tm, wm, S = _means(q, tau, wrench, path_sliding(current, q, tau, threshold, path_threshold), runs)
        if previous is not None:
            turned = int((previous != S).sum()) if previous.shape == S.shape else S.size
            changed.append(turned)
            if turned == 0:
                break
        result = calibrate_rod(current, qm, tm, wm, q_sigma=q_sigma / np.sqrt(min(len(r) for r in runs)),
                               fit_torsion=fit_torsion, steps=steps, sliding=S, fit_friction=fit_friction,
                               fit_compliance=fit_compliance, loss=loss)
        # the next pass starts from this description but refits its sections from the nominal ones
        current = robot.replace(model="cosserat", load_cell_offsets=result.robot.load_cell_offsets,
                                load_cell_gains=result.robot.load_cell_gains,
                                friction_coefficient=result.robot.friction_coefficient,
                                actuation_compliance=result.robot.actuation_compliance)
        previous, used = S, k + 1
    return FrictionCalibration(result, len(runs), used, changed)


def recording_errors(robot: Robot, q, tau, wrench, *, threshold: float = RECORDING_THRESHOLD,
                     min_still: int = MIN_STILL, use_sliding: bool = True, steps: int | None = None,
                     path_threshold: float = DEFAULT_PATH_THRESHOLD) -> dict:
    """Wrench errors of the rod from q (:func:`wrench_errors`) at the loaded held samples of a time-ordered
    recording (still, nonzero truth wrench), with the sliding directions from the path history (zeros when
    ``use_sliding`` is False: friction ignored).  Adds ``"index"``: the samples judged."""
    q, tau, wrench = np.asarray(q, float), np.asarray(tau, float), np.asarray(wrench, float)
    runs = still_stretches(robot, q, tau, threshold, min_still)
    held = np.concatenate(runs) if runs else np.zeros(0, int)
    held = held[np.abs(wrench[held]).max(axis=1) > 0.0]
    S = path_sliding(robot, q, tau, threshold, path_threshold)[held]
    errors = wrench_errors(robot, tau[held], wrench[held], q=q[held], steps=steps,
                           sliding=S if use_sliding else np.zeros_like(S))
    errors["index"] = held
    return errors
