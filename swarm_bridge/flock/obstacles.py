"""Obstacles: vertical cylinders known to every agent (swarm ENU frame, metres).

A cylinder is its axis ``center = (east, north)`` and its ``radius``; it is infinitely
tall, so only the horizontal position of an agent counts (a 3-D flock's altitude does
not). The quantities here are shared by the strategy (which steers around the
obstacles), the safety filter (one barrier per obstacle) and the metrics (clearance).
"""

from __future__ import annotations

from typing import Annotated, NamedTuple

import numpy as np

from swarm_bridge.section import Finite, Section, positive


class ObstacleConfig(Section):
    """One ``[[obstacle]]`` table: a vertical cylinder known to every agent."""

    center: tuple[Finite, Finite] = (0.0, 0.0)  # m: axis position [east, north], swarm ENU
    radius: Annotated[float, positive("a finite radius > 0")] = 1.0  # m


def triples(obstacles: tuple[ObstacleConfig, ...]) -> tuple[tuple[float, float, float], ...]:
    """The ``[[obstacle]]`` tables as ``(east, north, radius)`` triples, m."""
    return tuple((o.center[0], o.center[1], o.radius) for o in obstacles)


class Cylinders(NamedTuple):
    """Obstacles as arrays: ``centers`` (O, 2) ENU m and ``radii`` (O,) m."""

    centers: np.ndarray
    radii: np.ndarray

    @classmethod
    def of(cls, obstacles: tuple[tuple[float, float, float], ...]) -> Cylinders:
        """From ``(east, north, radius)`` triples (m)."""
        table = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        return cls(table[:, :2].copy(), table[:, 2].copy())

    @property
    def count(self) -> int:
        """How many obstacles."""
        return int(self.radii.shape[0])


class SurfaceGeometry(NamedTuple):
    """Where agents are relative to each obstacle surface; shapes (M, O) and (M, O, f).

    ``clearance`` is the horizontal distance (m) from the agent to the surface, negative
    inside; ``normal`` the unit horizontal vector from the axis to the agent (the
    outward normal of the surface there; zero for an agent exactly on the axis) and
    ``axis_distance`` the horizontal distance (m) to the axis.
    """

    clearance: np.ndarray
    normal: np.ndarray
    axis_distance: np.ndarray


def surface_geometry(positions: np.ndarray, cylinders: Cylinders) -> SurfaceGeometry:
    """Clearance and outward normal of each obstacle at each of ``positions`` (M, f), m."""
    f = positions.shape[1]
    rel = np.zeros((positions.shape[0], cylinders.count, f))
    rel[..., :2] = positions[:, None, :2] - cylinders.centers[None, :, :]
    axis_distance = np.sqrt(np.einsum("mof,mof->mo", rel, rel))
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = np.where(axis_distance[..., None] > 0.0, rel / axis_distance[..., None], 0.0)
    return SurfaceGeometry(axis_distance - cylinders.radii[None, :], normal, axis_distance)


def clearance(positions: np.ndarray, cylinders: Cylinders) -> float:
    """Smallest clearance (m) of any of ``positions`` (..., f) to any obstacle surface,
    negative inside one; ``inf`` without obstacles or positions."""
    flat = np.asarray(positions, dtype=float).reshape(-1, positions.shape[-1])
    if cylinders.count == 0 or flat.shape[0] == 0:
        return float("inf")
    return float(surface_geometry(flat, cylinders).clearance.min())


def steer(positions: np.ndarray, velocity: np.ndarray, cylinders: Cylinders, reach: float,
          look: float) -> tuple[np.ndarray, np.ndarray]:
    """A strategy's way around the obstacles: a position shift and a turned velocity.

    Parameters
    ----------
    positions : (M, f) agent positions, m; ``velocity`` (M, f) their velocity references,
        m/s, swarm ENU.
    reach : clearance (m) below which an obstacle pushes: the shift is ``(reach -
        clearance) n`` summed over the obstacles (n the outward normal), like a
        neighbour closer than the spacing (Olfati-Saber's beta agent on the surface).
    look : clearance (m) within which an obstacle turns the reference: the part of the
        velocity toward an obstacle's axis is turned along its surface (to the side the
        reference already leans to, counter-clockwise when it points straight at the
        axis), in full at the surface and fading out (cosine) at ``look``. The speed is
        kept, so that an agent heading for a destination behind an obstacle slides round
        it instead of stopping in front of it.

    Returns the shift (M, f), m, and the turned velocity reference (M, f), m/s.
    """
    if cylinders.count == 0:
        return np.zeros_like(positions), velocity
    surface = surface_geometry(positions, cylinders)
    n = surface.normal
    push = np.maximum(reach - surface.clearance, 0.0)
    shift = np.einsum("mo,mof->mf", push, n)
    tangent = np.zeros_like(n)
    tangent[..., 0], tangent[..., 1] = -n[..., 1], n[..., 0]
    v = velocity
    for k in range(cylinders.count):
        inward = -np.einsum("mf,mf->m", v, n[:, k])
        side = np.where(np.einsum("mf,mf->m", v, tangent[:, k]) < 0.0, -1.0, 1.0)
        x = np.clip(surface.clearance[:, k] / look, 0.0, 1.0)
        weight = 0.5 * (1.0 + np.cos(np.pi * x)) * (inward > 0.0)
        turn = weight * np.maximum(inward, 0.0)
        v = v + turn[:, None] * (n[:, k] + side[:, None] * tangent[:, k])
    return shift, v
