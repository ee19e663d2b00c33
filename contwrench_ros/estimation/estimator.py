"""Intrinsic wrench estimation (15)-(17) and the performance index (22)-(23), for any linear model.

The model (:mod:`contwrench_ros.models`, chosen by name) gives the system
(15) ``J_nx^T W_s = grad E - J_nq^T tau`` of each sample; it is solved here
through the SVD of J_nx^T, truncated at ``rcond`` times its largest
singular value:

* full rank with n = 3: the inverse (17);
* n > 3: least squares, ``(J_nx J_nx^T)^-1 J_nx`` (17);
* rank deficient (n < 3, or a straight segment): the minimum-norm part of
  (16), plus a null-space part chosen by a prior (:mod:`~contwrench_ros.estimation.priors`:
  ``min_norm``, ``force``, ``direction``).

A sample is rejected (``valid = False``, a zero wrench and a reason naming
the rule and its value) only where

* the system its prior solves is numerically rank-deficient: a singular
  value at or below ``rcond`` times the largest, the rule by which the
  pseudo-inverse truncates (:mod:`~contwrench_ros.estimation.priors`); or
* its amplification chi (23) exceeds ``max_chi`` (default
  :data:`DEFAULT_MAX_CHI`): a load-cell error of 1 N could move the wrench
  by up to chi newtons (N per N; per metre for torques), so such an answer
  says more about the load-cell noise than about the load.

The same rule holds for every prior and for every model (a model that
solves for itself, the rod, reports the rank of its prior's system and its
chi; :func:`amplification_rule` applies the rule to its result).

Square, well-conditioned systems (n = 3, Frobenius condition below ``1 / rcond``) skip the SVD: a
batch inverts its (N, 6, 6) stack by LU (numpy); one sample may take the model's private fast path
(``Model.solve_one``, for constant curvature one LAPACK ``dgesv`` on floats).  Both are LU with partial
pivoting, so the two paths agree to rounding times the condition number (the tests check ``1e-15 cond``),
not bit for bit.

The index chi (23) is ``|| (J_nx^T)^+ J_nq^T ||_F`` with the same truncated
pseudo-inverse (or the prior's solution operator), in SI units;
``||dW|| <= chi ||d tau||`` is the last term of the bound (22).  Nothing
here returns NaN: non-finite or out-of-range inputs are reported per sample
in ``reason`` and their wrench is zero with ``valid = False``.  A model that
is not linear in W supplies its own ``estimate`` behind the same result.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from contwrench_ros.core import parallel
from contwrench_ros.core.linalg import as_batch as _as_batch, as_samples, frobenius_inner, truncated_pinv
from contwrench_ros.models import MODELS, get_model
from contwrench_ros.models.base import LinearSystem, Model, WrenchEstimate, friction_ignored
from contwrench_ros.models.constant_curvature.model import MAX_BENDING_ANGLE  # re-exported: the constant-curvature range
from contwrench_ros.estimation.priors import PRIORS, REGISTRY, get_prior
from contwrench_ros.core.robot import Robot

__all__ = [
    "PRIORS",
    "DEFAULT_RCOND",
    "MAX_BENDING_ANGLE",
    "WrenchEstimate",
    "estimate_from_joint_values",
    "estimate_wrench",
    "performance_index",
    "error_bound",
    "check_samples",
    "InputError",
    "DEFAULT_MAX_CHI",
    "amplification_rule",
    "as_sliding",
    "path_joint_values",
    "friction_ignored",
]

DEFAULT_RCOND = 1e-6
# Largest amplification chi (23) [N per N] an answer may have: a load-cell error of 0.01 N may then move the
# wrench by up to 1 N. Rejects the nearly straight robot whose 0.1 N on one load cell reads as 29 N along its
# axis (chi 891) and answers ordinary bent poses (chi 1-10; Table II poses: median 0.9, p99 86).
DEFAULT_MAX_CHI = 500.0


class InputError(ValueError):
    """An input sample cannot be used; the message says why."""


def model_of(robot: Robot, model: str | Model | None = None) -> Model:
    """The model to use: ``model`` (a name or a Model) if given, else the robot description's."""
    if model is None:
        model = robot.model
    if isinstance(model, Model):
        return model
    found = MODELS.get(model)
    return found if found is not None else get_model(model)


def as_sliding(robot: Robot, sliding, batch_shape: tuple | None = None) -> np.ndarray | None:
    """The sliding directions (N, 3n) int8 of a batch, or None; ValueError naming ``sliding`` when bad.

    ``sliding`` (.., 3n): each backbone's direction in the canonical order,
    +1 sliding toward the base (its q decreasing), -1 away from it, 0
    unknown (no friction assumed on it); broadcast to ``batch_shape``.
    """
    if sliding is None:
        return None
    arr = np.asarray(sliding)
    if arr.dtype == object or not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"sliding: expected numbers -1, 0 or +1, got {arr.dtype} values")
    n = robot.n_joints
    if batch_shape is not None and arr.ndim and arr.shape[-1] == n and arr.size == n * int(np.prod(batch_shape)):
        arr = arr.reshape(tuple(batch_shape) + (n,))  # the same rows, flat or shaped
    flat = as_samples(arr, n, arr.shape[:-1] if batch_shape is None else tuple(batch_shape), "sliding")
    bad = ~np.isin(flat, (-1.0, 0.0, 1.0))
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(f"sliding: values must be -1, 0 or +1 (one per backbone), got {float(flat[row, col])!r} "
                         f"for {robot.joint_names[col]}")
    return flat.astype(np.int8)


def path_joint_values(robot: Robot, q, tau, subtract_offsets: bool = True) -> np.ndarray:
    """The backbone paths' q (.., 3n) from measured joint positions: actuation compliance compensated.

    ``q_path = q_measured - c tau`` with c the description's
    ``actuation_compliance`` and tau the corrected joint forces (load-cell
    offsets and gains applied unless ``subtract_offsets`` is False), the
    forces the actuation lines carry; q itself without compliance.
    """
    q = np.asarray(q, float)
    if not robot.has_actuation_compliance:
        return q
    tau = np.asarray(tau, float)
    return robot.path_joint_values(q, robot.corrected_joint_forces(tau) if subtract_offsets else tau)


def check_samples(robot: Robot, psi: np.ndarray, tau: np.ndarray | None = None,
                  model: str | Model | None = None) -> np.ndarray:
    """Per-sample reasons ('' when usable) for flat arrays psi (N, 2n), tau (N, 3n), by the model's checks."""
    return model_of(robot, model).check(robot, psi, tau)


def _pseudo_inverse(system: LinearSystem, rcond: float):
    """(J_nx^T)^+ (N, 6, 2n) and the numerical rank of J_nx^T, truncated at ``rcond``.

    Square systems (n = 3) are inverted by LU (``np.linalg.inv``); a sample is
    kept on that path only when its Frobenius condition number
    ``||A||_F ||A^-1||_F`` (an upper bound of the 2-norm condition) is below
    ``1 / rcond``, so the truncation rule cannot apply to it and the result is
    the SVD's.  Samples the model flags as singular (a straight segment),
    others above the bound, and every non-square system go through the
    truncated SVD.
    """
    A, normA2 = system.A, system.norm_a2
    N, m, _ = A.shape
    if m != 6:
        return truncated_pinv(A, rcond)
    rank = np.full(N, 6, dtype=np.int64)
    fast = ~system.singular if system.singular.shape == (N,) else np.ones(N, dtype=bool)
    X = None
    if fast.any():
        Af = A if fast.all() else A[fast]  # inv gathers each matrix itself: no contiguous copy first
        try:
            Xf = np.linalg.inv(Af)
        except np.linalg.LinAlgError:  # an exactly singular sample among them: all through the SVD
            Xf = None
            fast[:] = False
        if Xf is not None:
            nA2 = normA2 if Af is A else normA2[fast]
            good = np.sqrt(nA2 * frobenius_inner(Xf, Xf)) * rcond < 1.0
            if fast.all() and good.all():
                return Xf, rank
            X = np.empty((N, 6, 6))
            idx = np.flatnonzero(fast)
            X[idx[good]] = Xf[good]
            fast[idx[~good]] = False
    if X is None:
        X = np.empty((N, 6, 6))
    slow = np.flatnonzero(~fast)
    X[slow], rank[slow] = truncated_pinv(A[slow], rcond)
    return X, rank


def _fast_single(model: Model, robot: Robot, psi, tau, tool_offset, rcond: float, subtract_offsets: bool,
                 max_chi: float):
    """:func:`estimate_wrench` of one plain min-norm sample by the model's fast path, or None.

    Skips the batch bookkeeping (shapes, reason arrays, chunking) that costs
    more than the estimate itself at one sample; any input it does not
    recognise goes to the general path, which validates and reports it.
    """
    try:
        if len(psi) != robot.n_config or len(tau) != robot.n_joints:  # a batch, or the wrong size
            return None
        p = psi.tolist() if isinstance(psi, np.ndarray) else [float(v) for v in psi]
        t = tau.tolist() if isinstance(tau, np.ndarray) else [float(v) for v in tau]
    except (TypeError, ValueError):
        return None
    if not (isinstance(p[0], float) and isinstance(t[0], float) and rcond > 0.0):
        return None
    one = model.solve_one(robot, p, t, tool_offset, rcond, subtract_offsets)
    if one is None or one[1] is None:
        return None
    W, chi, cond, residual = one[1][:4]
    if not chi <= max_chi:  # amplified: the general path rejects it with its reason
        return None
    # numpy scalars: 0-d like the batch fields of a single sample, cheaper than 0-d arrays;
    # positional, in field order (keywords cost more than the estimate's last steps)
    return WrenchEstimate(W, np.float64(chi), _RANK6, np.float64(min(cond, 1e16)), np.float64(residual),
                          np.True_, _NO_REASON, "min_norm", model.name)


_RANK6, _NO_REASON = np.int64(6), np.str_("")  # immutable numpy scalars, shared by every fast result


def _apply(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Matrix-vector product over a stack: (N, i, j) @ (N, j) -> (N, i) (einsum: cheaper than matmul here)."""
    return np.einsum("nij,nj->ni", M, v)


def estimate_wrench(
    robot: Robot,
    psi,
    tau,
    prior: str = "min_norm",
    tool_offset: Sequence[float] | None = None,
    direction: Sequence[float] | None = None,
    rcond: float = DEFAULT_RCOND,
    subtract_offsets: bool = True,
    *,
    model: str | Model | None = None,
    prior_options=None,
    max_chi: float = DEFAULT_MAX_CHI,
    stream: bool | None = None,
    sliding=None,
) -> WrenchEstimate:
    """Sensed wrench W_s (16)/(17) from configuration psi (..., 2n) and joint forces tau (..., 3n).

    ``model`` (a name of :data:`~contwrench_ros.models.MODELS` or a model)
    defaults to the robot description's ``model``.  ``robot.load_cell_offsets``
    are subtracted from tau first unless ``subtract_offsets`` is False.  The
    prior's options are ``prior_options`` (its options type) or built from
    ``direction`` (in {b1}, for the ``direction`` prior).  Rows with unusable
    input, or whose prior is not observable, get ``valid = False``, a reason
    and a zero wrench; so do rows whose prior's system is rank-deficient or whose
    chi exceeds ``max_chi`` [N per N] (module docstring).  ``stream`` (a model that
    solves for itself, the rod): True when the rows are one time series (warm
    starts), False when they are independent samples (cold starts); None: the
    model's default.  ``sliding`` (.., 3n) in {-1, 0, +1}: the backbones' sliding
    directions (:func:`as_sliding`), passed to a model with the capability
    ``friction`` (the rod, with ``robot.friction_coefficient``); a model
    without it (constant curvature) ignores them (:func:`friction_ignored`).  A batch runs in blocks of CHUNK_SIZE samples; one of
    ``parallel.MIN_PARALLEL_ROWS`` or more is split between helper processes
    (:mod:`~contwrench_ros.core.parallel`), with the same results.
    """
    mech = model_of(robot, model)
    if sliding is not None:  # checked for every model; passed on to one that models friction
        shape = np.shape(psi)[:-1]
        sliding = as_sliding(robot, sliding, shape).reshape(shape + (robot.n_joints,))
    frictional = sliding is not None and mech.estimate is not None and mech.provides("friction")
    if prior == "min_norm" and mech.estimate is None:
        one = _fast_single(mech, robot, psi, tau, tool_offset, rcond, subtract_offsets, max_chi)
        if one is not None:
            return one
    entry = get_prior(prior)
    if not rcond > 0.0:
        raise ValueError(f"rcond: must be > 0, got {rcond}")
    if not max_chi > 0.0:  # inf: no amplification limit
        raise ValueError(f"max_chi: must be > 0 (N per N), got {max_chi}")
    options = prior_options if prior_options is not None else entry.options.build(direction=direction)
    if not isinstance(options, entry.options):
        raise ValueError(f"prior_options: the {prior!r} prior takes {entry.options.__name__}, "
                         f"got {type(options).__name__}")
    if mech.estimate is not None:  # a model that is not linear in W solves for itself
        more = {} if stream is None else {"stream": bool(stream)}  # the rod: warm starts only along a stream
        if frictional:
            more["sliding"] = sliding
        est = mech.estimate(robot, psi, tau, prior=prior, prior_options=options, tool_offset=tool_offset,
                            rcond=rcond, subtract_offsets=subtract_offsets, **more)
        return amplification_rule(est, robot, psi, max_chi, rcond)
    flat, shape = _as_batch(robot, psi, robot.n_config, "psi")
    tau_flat = as_samples(tau, robot.n_joints, shape, "tau")
    N = flat.shape[0]
    if N > CHUNK_SIZE:  # blocks that stay in the caches, shared with the helper processes
        job = (mech.name, robot, prior, dataclasses.asdict(options), tool_offset, rcond, subtract_offsets, max_chi)
        out, why = parallel.map_rows(_estimate_rows, (flat, tau_flat), _ROW_OUTPUTS, job)
        reasons = np.full(N, "", dtype=object)
        reasons[list(why)] = list(why.values())
        fields = (out[:, :6], out[:, 6], out[:, 7].astype(np.int64), out[:, 8], out[:, 9], out[:, 10] != 0.0,
                  reasons)
    else:
        fields = _estimate_flat(flat, tau_flat, mech, robot, prior, options, tool_offset, rcond, subtract_offsets,
                                max_chi)
    W, chi, rank, cond, residual, valid, reasons = (f.reshape(shape + f.shape[1:]) for f in fields)
    return WrenchEstimate(wrench=W, chi=chi, rank=rank, cond=cond, residual=residual,
                          valid=valid, reason=reasons, prior=prior, model=mech.name)


CHUNK_SIZE = 8192  # samples per block of a large batch (fastest here)
_ROW_OUTPUTS = 11  # wrench (6), chi, rank, cond, residual, valid


def _estimate_rows(flat: np.ndarray, tau_flat: np.ndarray, model_name: str, robot: Robot, prior: str,
                   options: dict, tool_offset, rcond, subtract_offsets, max_chi=DEFAULT_MAX_CHI):
    """One share of a large batch, for :func:`~contwrench_ros.core.parallel.map_rows`.

    Gets the model's name, the robot (sent as its description) and the
    prior's options as a mapping.  Returns the float outputs
    ``[wrench, chi, rank, cond, residual, valid]`` (n, 11) and the reasons
    of the rejected rows {row: reason}, computed block by block of
    CHUNK_SIZE samples.
    """
    mech = get_model(model_name)
    entry = get_prior(prior)
    opts = entry.options(**{k: tuple(v) if isinstance(v, list) else v for k, v in options.items()})
    out = np.empty((flat.shape[0], _ROW_OUTPUTS))
    why = {}
    for i in range(0, flat.shape[0], CHUNK_SIZE):
        W, chi, rank, cond, residual, valid, reasons = _estimate_flat(
            flat[i:i + CHUNK_SIZE], tau_flat[i:i + CHUNK_SIZE], mech, robot, prior, opts, tool_offset, rcond,
            subtract_offsets, max_chi)
        o = out[i:i + CHUNK_SIZE]
        o[:, :6] = W
        o[:, 6], o[:, 7], o[:, 8], o[:, 9], o[:, 10] = chi, rank, cond, residual, valid
        why.update((i + int(j), reasons[j]) for j in np.flatnonzero(~valid))
    return out, why


def _estimate_flat(flat, tau_flat, mech: Model, robot, prior, options, tool_offset, rcond, subtract_offsets,
                   max_chi: float = DEFAULT_MAX_CHI):
    """Estimation of flat arrays psi (N, 2n), tau (N, 3n); see :func:`estimate_wrench`."""
    N = flat.shape[0]
    if N == 1:
        psi1, tau1 = flat[0].tolist(), tau_flat[0].tolist()
        one = mech.solve_one(robot, psi1, tau1, tool_offset, rcond, subtract_offsets) if prior == "min_norm" \
            else None
        if one is not None and one[1] is not None and one[1][1] <= max_chi:
            W, chi, cond, residual = one[1][:4]
            return (W[None], np.array([chi]), np.array([6]), np.array([min(cond, 1e16)]),
                    np.array([residual]), np.array([True]), np.array([""], dtype=object))
        reason = one[0] if one is not None and one[1] is None else mech.check(robot, flat, tau_flat)[0]
        reasons = np.array([reason], dtype=object)
    else:
        reasons = mech.check(robot, flat, tau_flat)
    valid = reasons == ""
    if not valid.all():  # evaluate rejected rows at a harmless pose, zero them afterwards
        flat = np.where(valid[:, None], flat, np.tile([np.pi / 4, 0.0], robot.n_segments))
        tau_flat = np.where(valid[:, None], tau_flat, 0.0)
    if subtract_offsets:
        tau_flat = robot.corrected_joint_forces(tau_flat)
    W, chi, rank, cond, residual, observable = _solve_general(mech, flat, tau_flat, robot, prior, options,
                                                              tool_offset, rcond)
    unobservable = valid & ~observable
    amplified = valid & observable & ~(chi <= max_chi)
    if unobservable.any() or amplified.any():
        entry = REGISTRY[prior]
        reasons = reasons.copy()
        for i in np.flatnonzero(unobservable):
            reasons[i] = entry.describe_rank_deficient(flat[i].tolist(), rcond)
        for i in np.flatnonzero(amplified):
            reasons[i] = entry.describe_amplified(flat[i].tolist(), float(chi[i]), max_chi)
        valid = valid & ~unobservable & ~amplified
    if not valid.all():
        W = np.where(valid[:, None], W, 0.0)
        residual = np.where(valid, residual, 0.0)
    return W, chi, rank, cond, residual, valid, reasons


def amplification_rule(est: WrenchEstimate, robot: Robot, psi, max_chi: float = DEFAULT_MAX_CHI,
                       rcond: float = DEFAULT_RCOND) -> WrenchEstimate:
    """The rejection rule of the module docstring, applied to a model's own result ``est`` (in place).

    For a model that solves for itself (the rod): ``est.rank`` is the rank of
    the system its prior solves (k = 6, 3, 1 unknowns for ``min_norm``,
    ``force``, ``direction``, against 2n equations); a prior other than
    ``min_norm`` with rank below ``min(k, 2n)`` is rank-deficient (as for the
    linear model, ``min_norm`` answers with its minimum-norm part); any
    answer with chi above ``max_chi`` is amplified.  Returns ``est``.
    """
    entry = REGISTRY[est.prior]
    k = {"min_norm": 6, "force": 3, "direction": 1}[est.prior]
    valid, rank, chi = (np.atleast_1d(np.asarray(v)).reshape(-1) for v in (est.valid, est.rank, est.chi))
    deficient = valid & (rank < min(k, robot.n_config)) if est.prior != "min_norm" else np.zeros_like(valid)
    amplified = valid & ~deficient & ~(chi <= max_chi)
    if not (deficient.any() or amplified.any()):
        return est
    flat = np.asarray(psi, float)  # the measured configuration: psi (2n), or q (3n) for the rod from q
    flat = flat.reshape(-1, flat.shape[-1])
    reason = np.atleast_1d(np.asarray(est.reason, dtype=object)).reshape(-1).copy()
    for i in np.flatnonzero(deficient):
        reason[i] = entry.describe_rank_deficient(flat[i].tolist(), rcond)
    for i in np.flatnonzero(amplified):
        reason[i] = entry.describe_amplified(flat[i].tolist(), float(chi[i]), max_chi)
    keep = valid & ~deficient & ~amplified
    shape = np.shape(est.valid)
    wrench = np.where(keep[:, None], np.asarray(est.wrench).reshape(-1, 6), 0.0)
    est.wrench = wrench.reshape(shape + (6,))
    est.valid = keep.reshape(shape)
    est.reason = reason.reshape(shape)
    return est


def solution_operator(system: LinearSystem, prior: str, options, rcond: float):
    """The estimator's linear map of a batch: ``(Y, X, rank, solution)`` with ``W = Y b``.

    X is the truncated pseudo-inverse of J_nx^T (N, 6, 2n), ``rank`` its
    numerical rank, ``solution`` the prior's :class:`~contwrench_ros.estimation.priors.PriorSolution`
    and Y (N, 6, 2n) the operator that made its wrench (the prior's, else X);
    so ``dW/dtau = -Y J_nq^T`` (15), the map chi (23) and the covariance use.
    """
    X, rank = _pseudo_inverse(system, rcond)
    solution = REGISTRY[prior].solve(system, X, rcond, options)
    Y = X if solution.operator is None else solution.operator
    return Y, X, rank, solution


def _solve_general(mech: Model, flat, tau_flat, robot, prior, options, tool_offset, rcond):
    """Any n and prior: the model's stacked system (15), the truncated pseudo-inverse, the prior (16)."""
    system = mech.linear_system(robot, flat, tau_flat, tool_offset)
    A, b = system.A, system.b
    Y, X, rank, solution = solution_operator(system, prior, options, rcond)
    # chi (23): ||Y J_nq^T||_F^2 = trace(Y S Y^T), S = J_nq^T J_nq
    chi = np.sqrt(np.maximum(frobenius_inner(Y @ system.coupling, Y), 0.0))
    if solution.cond is None:
        cond = np.minimum(np.sqrt(system.norm_a2 * frobenius_inner(X, X)), 1e16)
        cond[rank < min(A.shape[1], 6)] = 1e16  # rank deficient: infinitely ill-conditioned
    else:
        cond = np.minimum(solution.cond, 1e16)
    if solution.observable is None:
        observable = np.ones(flat.shape[0], dtype=bool)
    else:
        observable = solution.observable
        chi = np.where(observable, chi, 1e16)  # not observable: unbounded amplification
    W = solution.wrench
    residual = np.sqrt(np.sum((_apply(A, W) - b) ** 2, axis=1))
    return W, chi, rank, cond, residual, observable


def performance_index(robot: Robot, psi, tool_offset: Sequence[float] | None = None,
                      rcond: float = DEFAULT_RCOND, *, model: str | Model | None = None) -> np.ndarray:
    """chi (23) = ||(J_nx^T)^+ J_nq^T||_F for psi (..., 2n), SI units; smaller senses better."""
    flat, shape = _as_batch(robot, psi, robot.n_config, "psi")
    return estimate_wrench(robot, flat, np.zeros((flat.shape[0], robot.n_joints)), tool_offset=tool_offset,
                           rcond=rcond, subtract_offsets=False, model=model).chi.reshape(shape)


def error_bound(chi, joint_force_error) -> np.ndarray:
    """Bound on ||dW|| from joint-force error, last term of (22): ``chi * ||d tau||``.

    ``joint_force_error`` is either the norm ||d tau|| or a vector (..., 3n).
    """
    err = np.asarray(joint_force_error, float)
    norm = err if err.ndim == 0 or np.ndim(chi) == err.ndim else np.linalg.norm(err, axis=-1)
    return np.asarray(chi, float) * norm


def estimate_from_joint_values(robot: Robot, q, tau, prior: str = "min_norm",
                               tool_offset: Sequence[float] | None = None, direction: Sequence[float] | None = None,
                               rcond: float = DEFAULT_RCOND, subtract_offsets: bool = True, *,
                               model: str | Model | None = None, stream: bool = False,
                               max_chi: float = DEFAULT_MAX_CHI, sliding=None, psi=None,
                               tracker_weight: float | None = None) -> WrenchEstimate:
    """W from joint values q (..., 3n) and joint forces tau (..., 3n): no configuration tracker (issue 27).

    A model whose configuration is a function of q (constant curvature:
    psi(q) in closed form) estimates from that psi; the rod
    (:mod:`~contwrench_ros.models.cosserat`) fits its own q(tau, W) to q.
    ``stream``: the rows are one time series (the rod may warm-start each
    from the one before); without it every row starts cold.  q is the
    measured joint position: the stretch of the actuation lines under their
    forces (``robot.actuation_compliance``) is taken off first
    (:func:`path_joint_values`), so both models see the backbone paths' q.
    ``sliding`` as for :func:`estimate_wrench`.

    With ``psi`` (..., 2n) and ``tracker_weight`` rho (m/rad) the tracker is fused with the encoders (the
    rod only): W fits q and rho times the end-disk tilts of psi in one least squares, each weighed by its
    noise (rho = encoder std / tracker std, :func:`contwrench_ros.models.cosserat.inverse.tilt_weight`).
    """
    mech = model_of(robot, model)
    if (psi is None) != (tracker_weight is None):
        raise ValueError("psi and tracker_weight: fusing the tracker with the encoders needs both")
    if psi is not None and mech.name != "cosserat":
        raise ValueError(f"psi: fusing the tracker with the encoders needs the rod (cosserat), not {mech.name}")
    q_path = path_joint_values(robot, q, tau, subtract_offsets)
    if mech.name == "cosserat":
        entry = get_prior(prior)
        options = entry.options.build(direction=direction)
        more = {}
        if sliding is not None and mech.provides("friction"):
            shape = np.shape(q)[:-1]
            more["sliding"] = as_sliding(robot, sliding, shape).reshape(shape + (robot.n_joints,))
        if psi is not None:
            more["tracker_weight"] = tracker_weight
        est = mech.estimate(robot, psi, tau, prior=prior, prior_options=options, tool_offset=tool_offset,
                            rcond=rcond, subtract_offsets=subtract_offsets, joint_values=q_path, stream=stream,
                            **more)
        return amplification_rule(est, robot, q, max_chi, rcond)
    with np.errstate(all="ignore"):
        psi = mech.configuration_from_joint_values(robot, q_path)
    return estimate_wrench(robot, psi, tau, prior, tool_offset, direction, rcond, subtract_offsets, model=mech,
                           max_chi=max_chi, sliding=sliding)
