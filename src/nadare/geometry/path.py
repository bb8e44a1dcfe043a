"""The path of an avalanche in plan: the steepest descent of the bed from the release,
and the distance along a path polyline (front position, runout, travel angle)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from nadare.geometry.terrain_walls import SurfaceLattice


def steepest_descent(
    lattice: SurfaceLattice, start: np.ndarray, max_points: int = 5000
) -> np.ndarray:
    """Plan polyline down the steepest descent of the bed from ``start`` (steps of one
    grid cell), stopping where the slope falls below 1° or the data ends."""
    step = lattice.grid_step
    pts = [np.asarray(start, float)]
    p = pts[0].copy()
    for _ in range(max_points):
        n = lattice.normal(p[:1], p[1:2])[0]
        g = -n[:2] / max(n[2], 1e-9)  # ∇h
        slope = np.hypot(*g)
        if not np.isfinite(slope) or slope < np.tan(np.radians(1.0)):
            break
        p = p - step * g / slope
        h = lattice.surface.height(p[:1], p[1:2])
        if not np.isfinite(h[0]):
            break
        pts.append(p.copy())
    return np.asarray(pts)


def path_coordinate(path: np.ndarray, plan: np.ndarray) -> np.ndarray:
    """Distance (m) along the plan polyline ``path`` of each point's projection onto it
    (the nearest point of the nearest of the two segments at the nearest vertex)."""
    if path.shape[1] == 1:
        return plan[:, 0] - path[0, 0]
    seg = np.diff(path, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    start = np.concatenate([[0.0], np.cumsum(length)])
    if path.shape[0] == 2:
        candidates = np.zeros((plan.shape[0], 1), dtype=np.int64)
    else:
        _, v = cKDTree(path).query(plan, k=1)
        candidates = np.stack([np.maximum(v - 1, 0), np.minimum(v, seg.shape[0] - 1)], axis=1)
    best_d = np.full(plan.shape[0], np.inf)
    best_s = np.zeros(plan.shape[0])
    for c in range(candidates.shape[1]):
        k = candidates[:, c]
        a = path[k]
        d = seg[k]
        l2 = np.maximum((d * d).sum(axis=1), 1e-300)
        t = ((plan - a) * d).sum(axis=1) / l2
        first, last = k == 0, k == seg.shape[0] - 1
        t = np.where(first, np.minimum(t, 1.0), t)  # before the start: negative distance
        t = np.where(last, np.maximum(t, 0.0), t)  # beyond the end: keeps growing
        t = np.where(~first & ~last, np.clip(t, 0.0, 1.0), t)
        foot = a + t[:, None] * d
        dist = np.hypot(*(plan - foot).T)
        better = dist < best_d
        best_d = np.where(better, dist, best_d)
        best_s = np.where(better, start[k] + t * length[k], best_s)
    return best_s
