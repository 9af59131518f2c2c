"""Routes of 2-D paths: which side of each obstacle a path passes, and mode mass.

A path's route (its homotopy class in the plane punctured at the obstacles' centres)
is written one letter per route point: ``"L"`` if the path passes the point on its
left-hand side as it travels, i.e. the point stays on the path's right and the swept
angle of ``p_t - c`` is negative (clockwise), ``"R"`` otherwise. Two paths with the
same letters can be deformed into each other without crossing a centre.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def swept_angles(
    positions: np.ndarray, points: Sequence[Sequence[float]]
) -> np.ndarray:
    """Total signed angle swept by ``p_t - c`` along each path, for each point.

    Args:
        positions: ``[S, T, 2]`` paths.
        points: ``[C, 2]`` route points.

    Returns:
        ``[S, C]`` angles in radians (counter-clockwise positive).
    """
    positions = np.asarray(positions, np.float64)
    centres = np.asarray(points, np.float64).reshape(-1, 2)
    rel = positions[:, None, :, :] - centres[None, :, None, :]  # [S, C, T, 2]
    angle = np.unwrap(np.arctan2(rel[..., 1], rel[..., 0]), axis=-1)
    return angle[..., -1] - angle[..., 0]


def route_labels(positions: np.ndarray, points: Sequence[Sequence[float]]) -> list[str]:
    """One route label per path, e.g. ``"LRR"`` for three route points.

    Args:
        positions: ``[S, T, 2]`` paths.
        points: ``[C, 2]`` route points.

    Returns:
        ``S`` labels.
    """
    swept = swept_angles(positions, points)
    return ["".join("L" if a < 0 else "R" for a in row) for row in swept]


def mode_mass(
    labels: Sequence[str], weights: np.ndarray | None = None, *, threshold: float = 0.1
) -> tuple[int, dict[str, float]]:
    """Posterior mass of each route and the number of routes above a threshold.

    Args:
        labels: one route label per sample.
        weights: ``[S]`` non-negative sample weights (default uniform).
        threshold: a route counts as a mode if it carries at least this mass.

    Returns:
        ``(modes, mass)``, ``mass`` maps route label to its share, largest first.
    """
    if len(labels) == 0:
        raise ValueError("mode_mass needs at least one sample, got 0")
    w = np.ones(len(labels)) if weights is None else np.asarray(weights, np.float64)
    if w.shape != (len(labels),) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(f"weights must be {len(labels)} finite non-negative numbers")
    total = w.sum()
    w = np.full(len(labels), 1.0 / len(labels)) if total <= 0 else w / total
    mass: dict[str, float] = {}
    for label, wi in zip(labels, w, strict=True):
        mass[label] = mass.get(label, 0.0) + float(wi)
    mass = dict(sorted(mass.items(), key=lambda kv: -kv[1]))
    modes = sum(1 for m in mass.values() if m >= threshold - 1e-9)
    return modes, mass


def feasible_routes(
    positions: np.ndarray,
    points,
    goal,
    collide: np.ndarray,
    *,
    tolerance: float = 1.0,
) -> list[str]:
    """The distinct routes (:func:`route_labels`) of the feasible paths.

    A path ``positions[s]`` is feasible if it never collides and ends within
    ``tolerance`` of ``goal`` (fig. 5 of Lambert et al. 2020 counts the routes
    these paths take).

    Args:
        positions: ``[S, T, 2]`` paths.
        points: ``[C, 2]`` route points.
        goal: ``[2]`` goal position.
        collide: ``[S]`` bool, whether each path ever enters an obstacle.
        tolerance: the largest final distance to the goal.

    Returns:
        The sorted distinct labels of the feasible paths.
    """
    positions = np.asarray(positions, np.float64)
    labels = route_labels(positions, points)
    final = np.linalg.norm(positions[:, -1] - np.asarray(goal)[None], axis=1)
    feasible = ~np.asarray(collide, bool) & (final < tolerance)
    return sorted({lab for lab, ok in zip(labels, feasible, strict=True) if ok})
