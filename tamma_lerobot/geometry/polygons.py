"""Planar convex polygons: (K, 2) arrays of vertices, counter-clockwise, metres.

Footprints of objects and subscenes on the floor or a table top; the gap between two of them is
what placement and room sampling keep positive.
"""

from __future__ import annotations

import numpy as np

from tamma_lerobot.geometry.transforms import rot2


def rect_polygon(centre, size, yaw: float) -> np.ndarray:
    """The rectangle of ``size`` (x, y) centred at ``centre``, turned by ``yaw``."""
    hx, hy = size[0] / 2, size[1] / 2
    P = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return P @ rot2(yaw).T + np.asarray(centre, float)[:2]


def in_rect(points, centre, size, yaw: float, margin_m: float = 0.0) -> np.ndarray:
    """Which of the points (N, 2+) (their x, y) lie in the rectangle of ``size`` (its first two
    entries: length along ``yaw``, width across) centred at ``centre`` (its x, y), grown by
    ``margin_m``: (N,) bool."""
    d = (np.asarray(points, float).reshape(-1, np.shape(points)[-1])[:, :2] - np.asarray(centre, float)[:2]) @ rot2(yaw)
    return (np.abs(d[:, 0]) <= size[0] / 2 + margin_m) & (np.abs(d[:, 1]) <= size[1] / 2 + margin_m)


def within_rect(p, centre, size, yaw: float, margin_m: float = 0.0) -> bool:
    """Whether the point ``p`` (its x, y) lies in the rectangle (``in_rect``)."""
    return bool(in_rect(np.asarray(p, float)[None, :2], centre, size, yaw, margin_m)[0])


def place_polygon(P_local: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """A polygon given in its own frame, placed at (x, y) turned by ``yaw``."""
    return np.asarray(P_local, float) @ rot2(yaw).T + [x, y]


def segment_point_distance(a, b, p) -> np.ndarray:
    """Distances (K,) of the points ``p`` (K, 2) from the segment ``a``-``b``."""
    a, b, p = np.asarray(a, float), np.asarray(b, float), np.atleast_2d(np.asarray(p, float))
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-18), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * ab - p, axis=1)


def convex_gap(P: np.ndarray, Q: np.ndarray) -> float:
    """Distance between two convex polygons (K, 2); negative (the largest separating-axis overlap,
    a lower bound on the penetration) when they overlap."""
    sep = -np.inf
    for A, B in ((P, Q), (Q, P)):
        E = np.roll(A, -1, axis=0) - A
        N = np.stack([E[:, 1], -E[:, 0]], 1)
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        pa, pb = A @ N.T, B @ N.T  # (K, n)
        s = np.maximum(pb.min(0) - pa.max(0), pa.min(0) - pb.max(0))
        sep = max(sep, float(s.max()))
    if sep < 0:
        return sep
    d = np.inf
    for A, B in ((P, Q), (Q, P)):
        for i in range(len(A)):
            d = min(d, float(segment_point_distance(A[i], A[(i + 1) % len(A)], B).min()))
    return d


def convex_hull_2d(points) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain) of (N, 2) points."""
    pts = sorted({(round(float(x), 9), round(float(y), 9)) for x, y in np.asarray(points, float)})
    if len(pts) < 3:
        return np.array(pts, float)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], float)
