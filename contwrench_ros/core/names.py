"""Matching named joint arrays to the canonical order (one rule for nodes and bags).

Joint forces, joint values and the configuration travel as sensor_msgs/JointState
with a ``name`` array; the core wants them in the canonical order of
``docs/conventions.md`` (backbones ``seg1_b1, seg1_b2, ...``; configuration
``theta_1, delta_1, ...``).  :func:`match_names` computes the permutation
and names everything that is wrong at once; :class:`NameOrder` caches it per
name list for a 1 kHz stream and also checks the values.  The nodes
(``nodes/messages.py``) and the bag reader (``bags.py``) both use these.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["MessageError", "NameOrder", "match_names"]

_CACHE_SIZE = 16


class MessageError(ValueError):
    """Data that cannot be used: ``reason`` (a short key a node counts) and ``detail``."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def match_names(given: Sequence[str], wanted: Sequence[str], what: str = "names") -> tuple[int, ...]:
    """Indices ``p`` with ``values_in_wanted_order = values_given[p]``.

    Raises :class:`MessageError` (a ValueError) listing every problem: duplicate
    given or wanted names, given names that are not wanted (``unknown``), and
    wanted names that are not given (``missing``).  ``reason`` is the first of
    ``duplicate_name``, ``unknown_name``, ``missing_name`` that applies.
    """
    given, wanted = [str(n) for n in given], [str(n) for n in wanted]
    problems: list[tuple[str, str]] = []
    for label, names in (("given", given), ("wanted", wanted)):
        seen: set[str] = set()
        dup = sorted({n for n in names if n in seen or seen.add(n)})
        if dup:
            problems.append(("duplicate_name", f"duplicate {label} names {dup}"))
    wanted_set, given_set = set(wanted), set(given)
    unknown = [n for n in given if n not in wanted_set]
    missing = [n for n in wanted if n not in given_set]
    if unknown:
        problems.append(("unknown_name", f"unknown names {unknown[:6]} (expected {wanted})"))
    if missing:
        problems.append(("missing_name", f"missing names {missing}"))
    if problems:
        raise MessageError(problems[0][0], f"{what}: " + "; ".join(text for _, text in problems))
    position = {n: i for i, n in enumerate(given)}
    return tuple(position[n] for n in wanted)


class NameOrder:
    """Reorders named JointState arrays into ``canonical`` order.

    ``limit`` bounds the absolute value of every entry (larger values are
    rejected as ``out_of_range``); ``what`` names the data in messages.
    Permutations are cached per name list, so a steady stream costs one dict
    lookup per message.
    """

    def __init__(self, canonical: Sequence[str], what: str, limit: float) -> None:
        names = [str(n) for n in canonical]
        if not names:
            raise ValueError(f"{what}: the list of names is empty")
        if len(set(names)) != len(names):
            raise ValueError(f"{what}: duplicate names in {names}")
        self.canonical = tuple(names)
        self.what = what
        self.limit = float(limit)
        self._cache: dict[tuple[str, ...], tuple[np.ndarray, tuple[int, ...]]] = {}

    @property
    def size(self) -> int:
        return len(self.canonical)

    def permutation(self, names: Sequence[str]) -> np.ndarray | None:
        """Index array p with ``canonical_values = values[p]``; None for no names."""
        found = self._lookup(names)
        return None if found is None else found[0]

    def _lookup(self, names: Sequence[str]) -> tuple[np.ndarray, tuple[int, ...]] | None:
        """The cached permutation of ``names`` as an array and as a tuple of ints."""
        if len(names) == 0:
            return None
        key = tuple(names)
        found = self._cache.get(key)
        if found is not None:
            return found
        order = match_names(key, self.canonical, self.what)
        if len(self._cache) >= _CACHE_SIZE:
            self._cache.clear()
        found = self._cache[key] = (np.array(order, dtype=np.intp), order)
        return found

    def values(self, names: Sequence[str], data, field: str) -> np.ndarray:
        """Canonical-order float array of ``data`` (a JointState field named ``field``).

        Works on the message's own sequence (``array.array`` in rclpy) with
        Python floats: at 1 kHz, a handful of numpy calls per field would cost
        more than the reordering itself.
        """
        size = len(data)
        if size == 0:
            raise MessageError("empty", f"{self.what}: '{field}' is empty "
                               f"(expected {self.size} values)")
        found = self._lookup(names)
        if found is None:
            if size != self.size:
                raise MessageError("wrong_length", f"{self.what}: '{field}' has {size} "
                                   f"values, expected {self.size} (no names given)")
            values = [float(v) for v in data]
        else:
            if size != len(names):
                raise MessageError("wrong_length", f"{self.what}: '{field}' has {size} "
                                   f"values for {len(names)} names")
            values = [float(data[i]) for i in found[1]]
        limit = self.limit
        if not all(-limit <= v <= limit for v in values):  # NaN fails every comparison
            if not all(math.isfinite(v) for v in values):
                raise MessageError("non_finite", f"{self.what}: '{field}' contains NaN or inf")
            raise MessageError("out_of_range", f"{self.what}: '{field}' has a value beyond "
                               f"{limit:g} (largest |value| {max(map(abs, values)):.3g})")
        return np.array(values)
