"""Safety-Gymnasium's pseudo-lidar, vectorized over robots, objects and object groups.

Each robot sees each group of objects (red goal, blue goal, hazards, vases) through ``num_bins``
bins around its yaw. An object at egocentric distance d and angle a lands in bin
``floor(a / bin_size)`` with reading ``max(0, max_dist - d) / max_dist``; with aliasing the next
bin gets ``alias * reading`` and the previous ``(1 - alias) * reading``, where ``alias`` is the
fractional position of a inside its bin. A bin keeps the largest reading of its group. The
egocentric vector is ``(p - robot_pos) @ robot_xmat`` with the object's z set to 0, exactly as
Safety-Gymnasium computes it (so a tilted Ant torso slightly shifts the readings).
"""

from __future__ import annotations

import numpy as np

NUM_BINS = 16
MAX_DIST = 3.0


def pseudo_lidar(origins: np.ndarray, rotations: np.ndarray, points: np.ndarray, group_starts: np.ndarray,
                 num_bins: int = NUM_BINS, max_dist: float = MAX_DIST) -> np.ndarray:
    """Lidar readings of every robot for every group.

    Args:
        origins: (R, 3) robot positions (world frame).
        rotations: (R, 3, 3) robot orientations (``data.xmat`` rows: body frame -> world).
        points: (M, 3) object positions, groups stored contiguously; their z is ignored (taken as 0).
        group_starts: (G,) index of each group's first point; every group must be non-empty.

    Returns:
        (R, G, num_bins) float64 readings in [0, 1].
    """
    rel = np.empty((origins.shape[0], points.shape[0], 3))
    rel[:, :, :2] = points[None, :, :2] - origins[:, None, :2]
    rel[:, :, 2] = -origins[:, None, 2]
    ego = rel @ rotations  # (R, M, 3): row vector times xmat = rotation into the body frame
    x, y = ego[..., 0], ego[..., 1]
    reading = np.maximum(0.0, max_dist - np.hypot(x, y)) / max_dist
    position = (np.arctan2(y, x) % (2 * np.pi)) / (2 * np.pi / num_bins)
    bins = np.floor(position)
    alias = position - bins
    bins = bins.astype(np.int64) % num_bins  # an angle that rounds to 2*pi is bin 0 with alias 0
    # One row of num_bins per (robot, object): with num_bins >= 3 a point's three bins differ, so
    # plain assignment suffices; the max over a group's objects is one reduceat.
    dense = np.zeros((*reading.shape, num_bins))
    flat = dense.reshape(-1)
    base = np.arange(reading.size).reshape(reading.shape) * num_bins
    flat[base + bins] = reading
    flat[base + (bins + 1) % num_bins] = alias * reading
    flat[base + (bins - 1) % num_bins] = (1.0 - alias) * reading
    return np.maximum.reduceat(dense, group_starts, axis=1)
