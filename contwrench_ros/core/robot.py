"""Robot description: segments, backbones, YAML loading and presets.

A multi-segment continuum robot (Xu & Simaan 2010, Fig. 1, Table II) is a
stack of ``n`` segments.  Each segment has one central primary backbone and
three secondary backbones at pitch radius ``r`` (angles ``(i-1) * 2 pi / 3``),
pushed and pulled by actuators whose load cells give the joint forces tau.

The YAML keys are listed in ``docs/conventions.md``; every key is checked
and an error names the key and the problem.  All values are SI.  The
top-level ``model:`` names the mechanics model (:mod:`contwrench_ros.models`,
default ``constant_curvature``).

Reading of the model corrections (25)/(26) used by the whole package (see
``models/constant_curvature/kinematics.py``): ``L_ti = L_t - r cos(delta_ti) (kappa_t phi_t - theta_tc)``
with ``phi_t = pi/2 - theta_tL`` the bending angle.  ``kappa = 1`` and
``theta_c = 0`` give the ideal model (2).
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = [
    "Backbone",
    "RodSection",
    "Segment",
    "Robot",
    "SegmentConstants",
    "RobotDescriptionError",
    "load_robot",
    "robot_from_dict",
    "robot_to_dict",
    "save_robot",
    "preset_path",
    "load_preset",
    "simple_robot",
    "DEFAULT_PRESET",
]

DEFAULT_PRESET = "xu_simaan_2010"


from contwrench_ros.core.robot_types import (Backbone, Robot, RobotDescriptionError, RodSection, Segment,
                                            SegmentConstants)


# --------------------------------------------------------------------------- YAML

_TOP_KEYS = {
    "name", "backbone_radius", "youngs_modulus", "gravity", "segments",
    "load_cell_offsets", "nested_backbone_energy", "description", "model", "poisson_ratio",
    "load_cell_gains", "friction_coefficient", "actuation_compliance", "configuration_source",
}
_SEGMENT_KEYS = {
    "length", "primary", "secondary", "mass_per_length", "kappa", "theta_c",
    "backbone_radius", "rod",
}
_ROD_KEYS = ("bending_stiffness", "torsional_stiffness", "axial_stiffness", "shear_stiffness")
_BACKBONE_KEYS = {"outer_diameter", "inner_diameter", "bending_stiffness", "youngs_modulus"}


# PyYAML follows YAML 1.1, where "62.0e9" (no exponent sign) is a string; the
# interface documents that spelling, so numeric strings of this form are accepted.
_YAML12_FLOAT = re.compile(r"^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?$")


def _number(value: Any, key: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, str) and _YAML12_FLOAT.match(value.strip()):
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RobotDescriptionError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise RobotDescriptionError(f"{key}: must be finite, got {value!r}")
    if positive and value <= 0.0:
        raise RobotDescriptionError(f"{key}: must be > 0, got {value!r}")
    if nonnegative and value < 0.0:
        raise RobotDescriptionError(f"{key}: must be >= 0, got {value!r}")
    return value


def _vector(value: Any, key: str, size: int) -> np.ndarray:
    if not isinstance(value, (list, tuple)):
        raise RobotDescriptionError(f"{key}: expected a list of {size} numbers, got {value!r}")
    if len(value) != size:
        raise RobotDescriptionError(f"{key}: expected {size} values, got {len(value)}")
    return np.array([_number(v, f"{key}[{i}]") for i, v in enumerate(value)])


def _mapping(value: Any, key: str, allowed: set[str]) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise RobotDescriptionError(f"{key}: expected a mapping, got {type(value).__name__}")
    unknown = sorted(set(map(str, value)) - allowed)
    if unknown:
        raise RobotDescriptionError(
            f"{key}: unknown key(s) {', '.join(unknown)} (allowed: {', '.join(sorted(allowed))})"
        )
    return value


def _backbone(spec: Any, key: str, default_modulus: float | None) -> Backbone:
    spec = _mapping(spec, key, _BACKBONE_KEYS)
    modulus = default_modulus
    if "youngs_modulus" in spec:
        modulus = _number(spec["youngs_modulus"], f"{key}.youngs_modulus", positive=True)
    if "bending_stiffness" in spec and "outer_diameter" not in spec:
        if "inner_diameter" in spec:
            raise RobotDescriptionError(f"{key}: inner_diameter needs outer_diameter")
        ei = _number(spec["bending_stiffness"], f"{key}.bending_stiffness", nonnegative=True)
        return Backbone(ei, youngs_modulus=modulus if "youngs_modulus" in spec else None)
    if "bending_stiffness" in spec:  # E I as given, with the tube it was measured on (a saved robot)
        ei = _number(spec["bending_stiffness"], f"{key}.bending_stiffness", nonnegative=True)
        outer = _number(spec["outer_diameter"], f"{key}.outer_diameter", positive=True)
        inner = _number(spec.get("inner_diameter", 0.0), f"{key}.inner_diameter", nonnegative=True)
        return Backbone(ei, outer, inner, modulus if "youngs_modulus" in spec else None)
    if "outer_diameter" not in spec:
        raise RobotDescriptionError(f"{key}: missing key outer_diameter (or bending_stiffness)")
    outer = _number(spec["outer_diameter"], f"{key}.outer_diameter", positive=True)
    inner = _number(spec.get("inner_diameter", 0.0), f"{key}.inner_diameter", nonnegative=True)
    if inner >= outer:
        raise RobotDescriptionError(
            f"{key}.inner_diameter: must be smaller than outer_diameter ({inner} >= {outer})"
        )
    if modulus is None:
        raise RobotDescriptionError(f"{key}: missing key youngs_modulus (none given at top level either)")
    return Backbone(modulus * Backbone.second_moment(outer, inner), outer, inner, modulus)


def _rod_section(spec: Any, key: str) -> RodSection:
    spec = _mapping(spec, key, set(_ROD_KEYS))
    missing = [k for k in _ROD_KEYS if k not in spec]
    if missing:
        raise RobotDescriptionError(f"{key}: missing key(s) {', '.join(missing)}")
    return RodSection(*(_number(spec[k], f"{key}.{k}", positive=True) for k in _ROD_KEYS))


def robot_from_dict(spec: Any, source: str = "<robot description>") -> Robot:
    """Build a :class:`Robot` from a parsed YAML mapping; errors name the key."""
    try:
        return _robot_from_dict(spec)
    except RobotDescriptionError as exc:
        raise RobotDescriptionError(f"{source}: {exc}") from None


def _robot_from_dict(spec: Any) -> Robot:
    spec = _mapping(spec, "robot description", _TOP_KEYS)
    for key in ("segments",):
        if key not in spec:
            raise RobotDescriptionError(f"missing key {key}")
    name = spec.get("name", "robot")
    if not isinstance(name, str):
        raise RobotDescriptionError(f"name: expected a string, got {name!r}")
    radius = None
    if "backbone_radius" in spec:
        radius = _number(spec["backbone_radius"], "backbone_radius", positive=True)
    modulus = None
    if "youngs_modulus" in spec:
        modulus = _number(spec["youngs_modulus"], "youngs_modulus", positive=True)
    gravity = _vector(spec.get("gravity", [0.0, 0.0, 0.0]), "gravity", 3)
    nested = spec.get("nested_backbone_energy", False)
    if not isinstance(nested, bool):
        raise RobotDescriptionError(f"nested_backbone_energy: expected true or false, got {nested!r}")
    raw_segments = spec["segments"]
    if not isinstance(raw_segments, list) or not raw_segments:
        raise RobotDescriptionError("segments: expected a non-empty list of segments")
    segments = []
    for t, raw in enumerate(raw_segments):
        key = f"segments[{t}]"
        raw = _mapping(raw, key, _SEGMENT_KEYS)
        for required in ("length", "primary", "secondary"):
            if required not in raw:
                raise RobotDescriptionError(f"{key}: missing key {required}")
        seg_radius = radius
        if "backbone_radius" in raw:
            seg_radius = _number(raw["backbone_radius"], f"{key}.backbone_radius", positive=True)
        if seg_radius is None:
            raise RobotDescriptionError(f"{key}: missing key backbone_radius (none given at top level)")
        length = _number(raw["length"], f"{key}.length", positive=True)
        kappa = _number(raw.get("kappa", 1.0), f"{key}.kappa", positive=True)
        theta_c = _number(raw.get("theta_c", 0.0), f"{key}.theta_c")
        if abs(theta_c) >= math.pi / 2:
            raise RobotDescriptionError(f"{key}.theta_c: must lie within (-pi/2, pi/2) rad, got {theta_c}")
        gamma = _number(raw.get("mass_per_length", 0.0), f"{key}.mass_per_length", nonnegative=True)
        primary = _backbone(raw["primary"], f"{key}.primary", modulus)
        secondary = _backbone(raw["secondary"], f"{key}.secondary", modulus)
        if primary.bending_stiffness + 3 * secondary.bending_stiffness <= 0.0:
            raise RobotDescriptionError(f"{key}: total bending stiffness is zero; the segment has no stiffness")
        if seg_radius >= length:
            raise RobotDescriptionError(
                f"{key}.backbone_radius: pitch radius {seg_radius} must be smaller than the length {length}"
            )
        rod = _rod_section(raw["rod"], f"{key}.rod") if "rod" in raw else None
        segments.append(Segment(length, seg_radius, primary, secondary, gamma, kappa, theta_c, rod))
    offsets = None
    if "load_cell_offsets" in spec:
        offsets = _vector(spec["load_cell_offsets"], "load_cell_offsets", 3 * len(segments))
    nu = _number(spec.get("poisson_ratio", 0.3), "poisson_ratio")
    if not -1.0 < nu < 0.5:
        raise RobotDescriptionError(f"poisson_ratio: must lie within (-1, 0.5), got {nu}")
    gains = None
    if "load_cell_gains" in spec:
        gains = _vector(spec["load_cell_gains"], "load_cell_gains", 3 * len(segments))
        if (gains <= 0.0).any():
            raise RobotDescriptionError(f"load_cell_gains: every gain must be > 0, got {gains.tolist()}")
    mu = _number(spec.get("friction_coefficient", 0.0), "friction_coefficient")
    if mu < 0.0:
        raise RobotDescriptionError(f"friction_coefficient: must be >= 0, got {mu}")
    compliance = None
    if "actuation_compliance" in spec:
        raw = spec["actuation_compliance"]
        compliance = (np.full(3 * len(segments), _number(raw, "actuation_compliance"))
                      if not isinstance(raw, (list, tuple))
                      else _vector(raw, "actuation_compliance", 3 * len(segments)))
    return Robot(name, tuple(segments), gravity, offsets, nested, _model_name(spec.get("model")), nu, gains,
                 mu, compliance, spec.get("configuration_source"))  # Robot checks its value


def _model_name(value: Any) -> str:
    """The ``model:`` key: a model's name (default constant_curvature).

    Only its form is checked here (this floor does not know the models); the
    registry (:func:`contwrench_ros.models.get_model`) rejects an unknown name,
    listing the models, where the model is looked up.
    """
    if value is None:
        return "constant_curvature"
    if not isinstance(value, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", value):
        raise RobotDescriptionError(f"model: expected a model name such as constant_curvature, got {value!r}")
    return value


def _backbone_to_dict(bb: Backbone) -> dict[str, float]:
    """A backbone's keys; E I is written whenever the tube does not give it back bit for bit."""
    if bb.outer_diameter is not None:
        out = {"outer_diameter": bb.outer_diameter, "inner_diameter": bb.inner_diameter or 0.0}
        if bb.youngs_modulus is not None:
            out["youngs_modulus"] = bb.youngs_modulus
        inner = bb.inner_diameter or 0.0
        if bb.youngs_modulus is None or \
                bb.youngs_modulus * Backbone.second_moment(bb.outer_diameter, inner) != bb.bending_stiffness:
            out["bending_stiffness"] = bb.bending_stiffness
        return out
    out = {"bending_stiffness": bb.bending_stiffness}
    if bb.youngs_modulus is not None:
        out["youngs_modulus"] = bb.youngs_modulus
    return out


def robot_to_dict(robot: Robot) -> dict[str, Any]:
    """The YAML mapping of a robot (per-segment radii and moduli written out).

    ``robot_from_dict(robot_to_dict(r))`` equals r bit for bit (a test holds it):
    the helper processes of :mod:`~contwrench_ros.core.parallel` receive robots this way.
    """
    segments = []
    for seg in robot.segments:
        segments.append({
            "length": seg.length,
            "backbone_radius": seg.pitch_radius,
            "primary": _backbone_to_dict(seg.primary),
            "secondary": _backbone_to_dict(seg.secondary),
            "mass_per_length": seg.mass_per_length,
            "kappa": seg.kappa,
            "theta_c": seg.theta_c,
        })
        if seg.rod is not None:
            segments[-1]["rod"] = dataclasses.asdict(seg.rod)
    out: dict[str, Any] = {
        "name": robot.name,
        "gravity": [float(g) for g in robot.gravity],
        "segments": segments,
    }
    if robot.nested_backbone_energy:
        out["nested_backbone_energy"] = True
    if robot.model != "constant_curvature":
        out["model"] = robot.model
    if robot.poisson_ratio != 0.3:
        out["poisson_ratio"] = robot.poisson_ratio
    if np.any(robot.load_cell_offsets != 0.0):
        out["load_cell_offsets"] = [float(v) for v in robot.load_cell_offsets]
    if np.any(robot.load_cell_gains != 1.0):
        out["load_cell_gains"] = [float(v) for v in robot.load_cell_gains]
    if robot.friction_coefficient != 0.0:
        out["friction_coefficient"] = robot.friction_coefficient
    if robot.has_actuation_compliance:
        c = robot.actuation_compliance
        out["actuation_compliance"] = float(c[0]) if np.all(c == c[0]) else [float(v) for v in c]
    if robot.configuration_source is not None:
        out["configuration_source"] = robot.configuration_source
    return out


def load_robot(path: str | os.PathLike[str]) -> Robot:
    """Load and validate a robot YAML file (yaml.safe_load only)."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise RobotDescriptionError(f"{path}: cannot read robot description: {exc.strerror or exc}") from None
    try:
        spec = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "invalid YAML"
        raise RobotDescriptionError(f"{path}: not valid YAML: {first}") from None
    return robot_from_dict(spec, source=str(path))


def save_robot(robot: Robot, path: str | os.PathLike[str], header: str = "") -> None:
    """Write a robot description atomically (temporary name, then rename)."""
    import yaml

    path = Path(path)
    text = "".join(f"# {line}\n" for line in header.splitlines())
    text += yaml.safe_dump(robot_to_dict(robot), sort_keys=False)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def preset_path(name: str = DEFAULT_PRESET) -> Path:
    """Path of an installed robot preset (``config/<name>.yaml``).

    Looks in the ament index share directory first (colcon install), then in
    the source tree next to this package.
    """
    candidates = []
    try:  # optional: only present in a ROS environment; not rclpy
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory("contwrench_ros")) / "config")
    except Exception:  # noqa: BLE001 - any failure means "not installed"
        pass
    candidates.append(Path(__file__).resolve().parents[2] / "config")
    for folder in candidates:
        candidate = folder / f"{name}.yaml"
        if candidate.is_file():
            return candidate
    raise RobotDescriptionError(
        f"robot preset {name!r} not found (looked in {', '.join(str(c) for c in candidates)})"
    )


def load_preset(name: str = DEFAULT_PRESET) -> Robot:
    """Load a shipped preset: ``xu_simaan_2010`` (Table II) or ``one_segment``."""
    return load_robot(preset_path(name))


def simple_robot(
    lengths: Sequence[float],
    pitch_radius: float = 0.003,
    outer_diameter: float = 0.000889,
    inner_diameter: float = 0.000762,
    youngs_modulus: float = 62.0e9,
    kappas: Sequence[float] | None = None,
    theta_cs: Sequence[float] | None = None,
    mass_per_length: float = 0.0,
    gravity: Sequence[float] = (0.0, 0.0, 0.0),
    name: str = "simple",
) -> Robot:
    """A robot whose segments share one backbone tube size (tests, design maps)."""
    ei = youngs_modulus * Backbone.second_moment(outer_diameter, inner_diameter)
    bb = Backbone(ei, outer_diameter, inner_diameter, youngs_modulus)
    n = len(lengths)
    kappas = [1.0] * n if kappas is None else list(kappas)
    theta_cs = [0.0] * n if theta_cs is None else list(theta_cs)
    segments = tuple(
        Segment(float(L), pitch_radius, bb, bb, mass_per_length, float(k), float(c))
        for L, k, c in zip(lengths, kappas, theta_cs)
    )
    return Robot(name, segments, np.asarray(gravity, float))
