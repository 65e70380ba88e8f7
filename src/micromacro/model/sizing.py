"""Sizing a flexible link: the bending stiffness EI that gives a target first *locked* natural
frequency (``micromacro flexify --frequency HZ``).

Locked: the link clamped at its root (its joint and every other joint held, the other flexible
links rigid), carrying what lies beyond it. Its frequencies are those of its own block of the
model's mass and stiffness matrices, ``K_l a = w^2 M_l a`` (the elastic equations of docs/method.md,
eq. (1), with the joints and the other links' coordinates held at zero), one bending family at a
time (the other family's coordinates held too), at the configuration ``q``.

The stiffness block is ``K_l = EI K_1`` (each assumed mode's stiffness, ``EI int phi''^2 dx``, and
the springs of its rigid segments are proportional to EI) and the mass block ``M_l`` does not
depend on EI (nor do the mode shapes: a clamped-mass shape depends on the tip body's mass and
inertia ratios, not on EI), so every frequency scales as ``sqrt(EI)``:
``EI = EI_0 (f / f_0)^2`` from one eigen-analysis at any ``EI_0`` (exact in this model;
``tests/test_sizing.py`` checks both the scaling and Euler-Bernoulli theory).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..exceptions import LinkNotFound, ParameterError

if TYPE_CHECKING:
    from .robot import FlexibleRobot

FAMILIES = ("primary", "transverse")


def family_slice(robot: FlexibleRobot, link: str, family: str = "primary") -> slice:
    """The coordinates (indices of ``q``) of one bending family of the flexible link ``link``.

    Raises:
        LinkNotFound: ``link`` is not a flexible link of ``robot``.
        ParameterError: ``family`` is not one of :data:`FAMILIES`, or the link has no such family.
    """
    if link not in robot.elastic_slices:
        raise LinkNotFound(link, list(robot.elastic_slices), what="flexible link")
    if family not in FAMILIES:
        raise ParameterError(f"bending family {family!r}: valid: {', '.join(FAMILIES)}", name="family", value=family)
    info = next(i for i in robot.links if i.name == link)
    k = FAMILIES.index(family)
    if k >= len(info.geometry.families):
        raise ParameterError(
            f"{link}: no {family} bending family (it bends in one plane: give it EI_transverse first)",
            name="family",
            value=family,
        )
    start = robot.elastic_slices[link].start + k * info.spec.modes
    return slice(start, start + info.spec.modes)


def locked_frequencies(
    robot: FlexibleRobot, link: str, family: str = "primary", q: np.ndarray | None = None
) -> np.ndarray:
    """The natural frequencies [Hz], ascending, of one bending family of ``link`` clamped at its
    root (joints and every other elastic coordinate held) at the configuration ``q`` (default:
    ``robot.neutral()``, or ``robot.default_pose()`` when the neutral pose is outside the joint
    limits: the pose ``micromacro inspect`` reports at)."""
    import scipy.linalg

    s = family_slice(robot, link, family)
    if q is None:
        q = robot.neutral()
        if robot.outside_limits(q):
            q = robot.default_pose()
    m = robot.mass_matrix(np.asarray(q, dtype=float))
    w2 = scipy.linalg.eigh(robot.stiffness_matrix[s, s], m[s, s], eigvals_only=True)  # K_l a = w^2 M_l a
    return np.sqrt(np.maximum(w2, 0.0)) / (2.0 * np.pi)


def ei_for_frequency(
    robot: FlexibleRobot,
    link: str,
    frequency_hz: float,
    family: str = "primary",
    q: np.ndarray | None = None,
) -> float:
    """The EI [N m^2] of ``link``'s bending family ``family`` whose first locked natural frequency
    (:func:`locked_frequencies`) is ``frequency_hz`` [Hz]: ``EI_0 (f / f_0)^2`` with ``EI_0`` the
    robot's own EI of that family and ``f_0`` its first locked frequency (exact: the frequencies
    scale as sqrt(EI), this module's docstring). The mode shape, modes and segments are the
    robot's.

    Raises:
        ParameterError: ``frequency_hz`` is not a positive finite number.
        LinkNotFound: ``link`` is not a flexible link of ``robot``.
    """
    f = float(frequency_hz)
    if not (np.isfinite(f) and f > 0.0):
        raise ParameterError(
            f"{link}: target frequency must be a positive number [Hz], got {frequency_hz!r}",
            name="frequency",
            value=frequency_hz,
        )
    info = next((i for i in robot.links if i.name == link), None)
    if info is None:
        raise LinkNotFound(link, list(robot.elastic_slices), what="flexible link")
    family_slice(robot, link, family)  # the family exists
    ei0 = float(info.geometry.families[FAMILIES.index(family)][1])
    f0 = float(locked_frequencies(robot, link, family, q)[0])
    return ei0 * (f / f0) ** 2
