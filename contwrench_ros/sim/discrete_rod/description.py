"""What the discrete rod reads off a robot description: sections, backbone offsets, elements, loads.

Derived here from the backbones (not taken from the package's rod model):
everything that crosses segment t, i.e. the primary and the three secondary
backbones of every segment k >= t, is one elastic section
(docs/cosserat.md, "Section stiffness"):

* bending ``EI_t`` = sum of E I over those backbones, torsion ``GJ_t`` = sum
  of ``E I / (1 + nu)`` (``G = E / (2 (1 + nu))``, ``J = 2 I``);
* axial ``EA_t`` and shear ``GA_t = E A / (2 (1 + nu))`` (shear factor 1)
  over the primary backbones crossing t (they need their diameters);
* a segment's ``rod:`` key overrides the four values.

Backbone i of segment t (canonical index 3 t + i) runs at the body offset
``r_t (cos s_i, sin s_i, 0)``, ``s_i = 2 pi i / 3``, through segments
0..t and ends on the end disk of segment t.  Each segment is cut into
``elements`` elements of equal length; gravity (``mass_per_length`` times
the robot's gravity) is lumped on the nodes, half of each element's weight
on either end.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from contwrench_ros.core.robot_types import Robot, RobotDescriptionError

__all__ = ["DiscreteRodData", "discrete_rod_data", "section_stiffness", "backbone_offsets"]


@dataclass(frozen=True, eq=False)
class DiscreteRodData:
    """Per element k (K = n M): ``h`` (K,), ``stiffness`` (K, 6) diag of [K_se, K_bt] = (GA, GA, EA, EI,
    EI, GJ), ``segment`` (K,); per backbone j: ``offsets`` (3n, 3), ``crosses`` (3n, K) bool;
    ``node_forces`` (K + 1, 3) gravity lumped on the nodes; ``ends`` (n,) the node of each end disk."""

    n: int
    elements: int
    h: np.ndarray
    stiffness: np.ndarray
    segment: np.ndarray
    offsets: np.ndarray
    crosses: np.ndarray
    node_forces: np.ndarray
    ends: np.ndarray

    @property
    def K(self) -> int:
        return self.h.size

    @property
    def length(self) -> float:
        return float(self.h.sum())


def section_stiffness(robot: Robot) -> np.ndarray:
    """(n, 4) EI [N m^2], GJ [N m^2], EA [N], GA [N] of every segment (the module docstring)."""
    nu = float(robot.poisson_ratio)
    rows = []
    for t, seg in enumerate(robot.segments):
        if seg.rod is not None:
            r = seg.rod
            rows.append((r.bending_stiffness, r.torsional_stiffness, r.axial_stiffness, r.shear_stiffness))
            continue
        ei = gj = ea = ga = 0.0
        for k in range(t, robot.n_segments):
            nested = robot.segments[k]
            bending = nested.primary.bending_stiffness + 3.0 * nested.secondary.bending_stiffness
            ei += bending
            gj += bending / (1.0 + nu)
            p = nested.primary
            if p.outer_diameter is None or p.youngs_modulus is None:
                raise RobotDescriptionError(
                    f"segments[{t}].rod: the discrete rod needs the section (bending_stiffness, "
                    f"torsional_stiffness, axial_stiffness, shear_stiffness): the primary backbone of "
                    f"segment {k} gives no diameters")
            area = math.pi * (p.outer_diameter ** 2 - (p.inner_diameter or 0.0) ** 2) / 4.0
            ea += p.youngs_modulus * area
            ga += p.youngs_modulus * area / (2.0 * (1.0 + nu))
        rows.append((ei, gj, ea, ga))
    table = np.array(rows, float)
    if not (np.isfinite(table).all() and (table > 0.0).all()):
        raise RobotDescriptionError(f"segments[].rod: the sections must be finite and > 0, got {table.tolist()}")
    return table


def backbone_offsets(robot: Robot) -> np.ndarray:
    """(3n, 3) body offset of every backbone in canonical order."""
    s = np.arange(3) * 2.0 * math.pi / 3.0
    return np.concatenate([r * np.stack([np.cos(s), np.sin(s), np.zeros(3)], axis=1) for r in robot.radii])


def discrete_rod_data(robot: Robot, elements: int) -> DiscreteRodData:
    """The discretized description of ``robot`` with ``elements`` elements per segment."""
    if int(elements) != elements or elements < 1:
        raise ValueError(f"elements: need an integer >= 1 per segment, got {elements!r}")
    M, n = int(elements), robot.n_segments
    lengths = np.asarray(robot.lengths, float)
    if not (np.isfinite(lengths).all() and (lengths > 0.0).all()):
        raise RobotDescriptionError(f"segments[].length: must be finite and > 0, got {lengths.tolist()}")
    table = section_stiffness(robot)
    segment = np.repeat(np.arange(n), M)
    h = lengths[segment] / M
    EI, GJ, EA, GA = table[segment].T
    stiffness = np.stack([GA, GA, EA, EI, EI, GJ], axis=1)
    owner = np.repeat(np.arange(n), 3)
    crosses = segment[None, :] <= owner[:, None]
    weight = (np.asarray(robot.gammas, float)[segment] * h)[:, None] * np.asarray(robot.gravity, float)[None, :]
    nodes = np.zeros((n * M + 1, 3))
    nodes[:-1] += 0.5 * weight
    nodes[1:] += 0.5 * weight
    ends = (np.arange(n) + 1) * M
    return DiscreteRodData(n, M, h, stiffness, segment, backbone_offsets(robot), crosses, nodes, ends)
