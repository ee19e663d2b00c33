"""Section stiffness of the lumped rod and the tendon offsets per segment.

Everything that crosses segment t (its own backbones and the nested ones of
every distal segment) is one rod with ``K_bt = diag(EI, EI, GJ)`` and
``K_se = diag(GA, GA, EA)``.  A segment's ``rod:`` key gives the four values;
otherwise they are derived from the backbones:

* ``EI_t`` = sum of E I over every backbone crossing t (primary and the
  three secondary backbones of each segment t' >= t);
* ``GJ_t`` = sum of G J with ``G = E / (2 (1 + nu))``, ``J = 2 I`` (tubes and
  rods), i.e. ``GJ = EI / (1 + nu)`` per backbone;
* ``EA_t`` = sum of E A over the primary backbones crossing t, and
  ``GA_t = k G A`` over the same with shear factor ``k = 1`` (as Rucker &
  Webster 2011 use; slender rods hardly shear, so the choice barely matters).

The secondary backbones are push-pull tendons: backbone i of segment t runs
at ``r_t [cos s_i, sin s_i, 0]``, ``s_i = (i-1) 2 pi / 3``, through segments
1..t.  Backbones of different segments at the same offset share one group
(their tensions add).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from contwrench_ros.core.robot import Robot, RobotDescriptionError

__all__ = ["RodSections", "rod_sections", "SHEAR_FACTOR"]

SHEAR_FACTOR = 1.0
BETA = 2.0 * math.pi / 3.0


@dataclass(frozen=True, eq=False)
class RodSections:
    """Per-segment stiffness (n, 4: EI, GJ, EA, GA) and tendon groups.

    ``groups[k]`` is the list of distinct offsets crossing segment k as
    (G_k, 3) body vectors; ``members[k]`` (3n, G_k) maps the 3n tensions onto
    the groups (1 where tendon j sits at group g); ``ending[k]`` (3, 3) the
    offsets of segment k's own backbones (the point loads at its end disk);
    ``offsets`` (3n, 3) the offset of every backbone in canonical order;
    ``friction`` the capstan coefficient mu of the backbones in the disks
    (``friction_coefficient``, docs/cosserat.md).
    """

    lengths: np.ndarray
    stiffness: np.ndarray
    groups: tuple
    members: tuple
    ending: tuple
    gamma: np.ndarray
    gravity: np.ndarray
    offsets: np.ndarray
    friction: float = 0.0

    @property
    def n(self) -> int:
        return len(self.lengths)


def _derived(robot: Robot, t: int) -> tuple[float, float, float, float]:
    nu = robot.poisson_ratio
    ei = gj = ea = ga = 0.0
    for k in range(t, robot.n_segments):
        seg = robot.segments[k]
        for bb, count in ((seg.primary, 1), (seg.secondary, 3)):
            ei += count * bb.bending_stiffness
            gj += count * bb.bending_stiffness / (1.0 + nu)
        p = seg.primary
        if p.outer_diameter is None or p.youngs_modulus is None:
            raise RobotDescriptionError(
                f"segments[{t}].rod: needed (bending_stiffness, torsional_stiffness, axial_stiffness, "
                f"shear_stiffness): the primary backbone of segment {k} gives no diameters")
        area = math.pi * (p.outer_diameter ** 2 - (p.inner_diameter or 0.0) ** 2) / 4.0
        ea += p.youngs_modulus * area
        ga += SHEAR_FACTOR * p.youngs_modulus / (2.0 * (1.0 + nu)) * area
    return ei, gj, ea, ga


def section_table(robot: Robot) -> np.ndarray:
    """(n, 4) EI [N m^2], GJ [N m^2], EA [N], GA [N] of every segment (given or derived)."""
    rows = []
    for t, seg in enumerate(robot.segments):
        if seg.rod is not None:
            r = seg.rod
            rows.append((r.bending_stiffness, r.torsional_stiffness, r.axial_stiffness, r.shear_stiffness))
        else:
            rows.append(_derived(robot, t))
    return np.array(rows, float)


def rod_sections(robot: Robot) -> RodSections:
    """The rod's sections and tendon groups for ``robot`` (cached on the robot object)."""
    cached = getattr(robot, "_cosserat_sections", None)
    if cached is not None:
        return cached
    n = robot.n_segments
    angles = np.arange(3) * BETA
    offsets = [np.stack([r * np.cos(angles), r * np.sin(angles), np.zeros(3)], axis=1)
               for r in robot.radii]
    groups, members, ending = [], [], []
    for k in range(n):
        keys: list[tuple[float, int]] = []
        member_cols = []
        for t in range(k, n):
            for i in range(3):
                key = (float(robot.radii[t]), i)
                if key not in keys:
                    keys.append(key)
                    member_cols.append(np.zeros(3 * n))
                member_cols[keys.index(key)][3 * t + i] = 1.0
        groups.append(np.array([[r * math.cos(angles[i]), r * math.sin(angles[i]), 0.0] for r, i in keys]))
        members.append(np.stack(member_cols, axis=1))
        ending.append(offsets[k])
    out = RodSections(lengths=np.array(robot.lengths, float), stiffness=section_table(robot),
                      groups=tuple(groups), members=tuple(members), ending=tuple(ending),
                      gamma=np.array(robot.gammas, float), gravity=np.array(robot.gravity, float),
                      offsets=np.concatenate(ending, axis=0),
                      friction=float(getattr(robot, "friction_coefficient", 0.0)))
    object.__setattr__(robot, "_cosserat_sections", out)
    return out
