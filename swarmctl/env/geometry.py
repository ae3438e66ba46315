"""Planar geometry on batched arrays: angle wrapping and swept segment-circle tests.

All functions broadcast over leading dimensions and never loop in Python.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """`angle` (rad, any shape) wrapped to the half-open interval (-pi, pi].

    Angles already inside are returned bit-for-bit unchanged.
    """
    out = angle - 2.0 * np.pi * np.ceil((angle - np.pi) / (2.0 * np.pi))
    return np.where(out > np.pi, out - 2.0 * np.pi, out)  # rounding just above -pi


def norm2(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis of size 2: (..., 2) -> (...)."""
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])


def segment_distance(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Smallest distance from the origin to the segment `start` -> `end`.

    start, end: (..., 2) coordinates relative to a circle's centre (m); returns (...) in m.
    For swept tests, take both endpoints relative to the centre at the same instants; if the
    centre moves linearly during the step this is the exact closest approach over the step.
    """
    dx = end[..., 0] - start[..., 0]
    dy = end[..., 1] - start[..., 1]
    dd = dx * dx + dy * dy
    sd = start[..., 0] * dx + start[..., 1] * dy
    t = np.clip(-sd / np.maximum(dd, 1e-300), 0.0, 1.0)
    cx = start[..., 0] + t * dx
    cy = start[..., 1] + t * dy
    return np.sqrt(cx * cx + cy * cy)


def time_to_go(dist: np.ndarray, speed: np.ndarray, heading_error: np.ndarray, arrived: np.ndarray,
               speed_floor: float) -> np.ndarray:
    """Eq. (16)'s remaining-time estimate t_go = d / V_C in s, V_C = max(v cos(phi), speed_floor).

    dist (m), speed (m/s), heading_error phi (rad, wrapped or not), arrived (bool), all of one
    shape; 0 where arrived.
    """
    closing = np.maximum(speed * np.cos(heading_error), speed_floor)
    return np.where(arrived, 0.0, dist / closing)


def bearing(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Bearing angle (rad, counter-clockwise from +x) from points `src` to `dst`, both (..., 2)."""
    return np.arctan2(dst[..., 1] - src[..., 1], dst[..., 0] - src[..., 0])
