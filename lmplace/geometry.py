"""Planar pose maths shared by every layer (maps, localization, studies).

Poses are ``(x, y, theta)`` in metres and radians, in the map frame as in ROS (x right, y up,
theta counter-clockwise from x). This module sits at the bottom of the layer order
(docs/design.md, section 6): it imports nothing from lmplace, so map readers (CARMEN logs) and
the filter use the same functions without ``maps`` importing ``localization``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["compose_pose", "relative_pose", "wrap_angle"]


def wrap_angle(a):
    """Angles wrapped to ``[-pi, pi)``."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def relative_pose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a⁻¹ ∘ b``: pose(s) ``b`` ``(..., 3)`` in the frame of ``a`` ``(..., 3)``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    dx = b[..., 0] - a[..., 0]
    dy = b[..., 1] - a[..., 1]
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[..., 2] - a[..., 2])], -1)


def compose_pose(a: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``a ∘ u``: apply increment(s) ``u`` (robot frame of ``a``) to pose(s) ``a``."""
    a = np.asarray(a, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([a[..., 0] + c * u[..., 0] - s * u[..., 1],
                     a[..., 1] + s * u[..., 0] + c * u[..., 1],
                     wrap_angle(a[..., 2] + u[..., 2])], -1)
