"""Rotations without pinocchio: quaternion -> matrix, matrix -> rotation vector (Pinocchio's ``log3``), and the 7-D
kinematic state the policy nodes and the dataset builder both compute.

:func:`log3` follows Pinocchio 3's ``log3_impl`` step by step (renormalise, the nominal branch with its
Taylor expansion near 0, the singular branch within ``precision<2>`` of pi), so a state built here equals
the one ``pin.log3`` gives to float rounding, near pi included (a test compares them). Every function takes
any leading batch axes.
"""
from __future__ import annotations

import numpy as np

_EPS = float(np.finfo(np.float64).eps)
_PREC = _EPS ** (1.0 / 3.0)  # TaylorSeriesExpansion<double>::precision<2>()


def quaternion_matrix(xyzw: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation of a quaternion (..., 4) ``[x y z w]``, normalised first (Eigen's formula).

    Args:
        xyzw: (..., 4) quaternion coefficients, norm > 0.
    """
    q = np.asarray(xyzw, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = (q[..., i] for i in range(4))
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    rows = ((1.0 - (tyy + tzz), txy - twz, txz + twy),
            (txy + twz, 1.0 - (txx + tzz), tyz - twx),
            (txz - twy, tyz + twx, 1.0 - (txx + tyy)))
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def _renormalize(rotation: np.ndarray) -> np.ndarray:
    """Pinocchio's ``renormalize_rotation_matrix``: unit columns 0 and 1, then two cross products."""
    c0 = rotation[..., :, 0] / np.linalg.norm(rotation[..., :, 0], axis=-1, keepdims=True)
    c1 = rotation[..., :, 1] / np.linalg.norm(rotation[..., :, 1], axis=-1, keepdims=True)
    c2 = np.cross(c0, c1)
    c0 = np.cross(c1, c2)
    return np.stack([c0, c1, c2], axis=-1)


def _singular_axis(rotation: np.ndarray, val: np.ndarray, i0: int) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio's ``compute_theta_axis<i0>``: (angle (...,), unit axis (..., 3)) from the diagonal term ``val``."""
    i1, i2 = (i0 + 1) % 3, (i0 + 2) % 3
    r = rotation
    sign = np.where(r[..., i2, i1] >= r[..., i1, i2], 1.0, -1.0)
    with np.errstate(invalid="ignore"):  # batched: every branch is computed, NaN where it is not the one taken
        s = np.sqrt(val + _EPS + _EPS * _EPS) * sign
    axis = np.empty(val.shape + (3,))
    axis[..., i0] = s / 2.0
    axis[..., i1] = 1.0 / (2.0 * s) * (r[..., i1, i0] + r[..., i0, i1])
    axis[..., i2] = 1.0 / (2.0 * s) * (r[..., i2, i0] + r[..., i0, i2])
    w = 1.0 / (2.0 * s) * (r[..., i2, i1] - r[..., i1, i2])
    norm = np.linalg.norm(axis, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return 2.0 * np.arctan2(norm, w), axis / norm[..., None]


def _singular(rotation: np.ndarray, trace: np.ndarray) -> np.ndarray:
    """The rotation vector near pi: the axis from the largest diagonal term."""
    val = 2.0 * np.diagonal(rotation, axis1=-2, axis2=-1) - trace[..., None] + 1.0
    results = [_singular_axis(rotation, val[..., i], i) for i in range(3)]
    first = np.where(val[..., 0] >= val[..., 2], 0, 2)
    second = np.where(val[..., 1] >= val[..., 2], 1, 2)
    pick = np.where(val[..., 0] >= val[..., 1], first, second)
    theta = np.choose(pick, [r[0] for r in results])
    axis = np.stack([np.choose(pick, [r[1][..., k] for r in results]) for k in range(3)], axis=-1)
    return theta[..., None] * axis


def log3(rotation: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vector (axis * angle, angle in [0, pi]) of rotation matrices (..., 3, 3), as ``pin.log3``.

    Args:
        rotation: (..., 3, 3), near-orthonormal (renormalised first, as Pinocchio does).
    """
    r = _renormalize(np.asarray(rotation, dtype=np.float64))
    trace = np.trace(r, axis1=-2, axis2=-1)
    cos_value = (trace - 1.0) / 2.0
    expansion = np.sqrt(2.0 * (1.0 - cos_value) + _EPS * _EPS)
    with np.errstate(invalid="ignore"):
        acos = np.arccos(np.clip(cos_value, -1.0, 1.0))
    theta = np.where(trace <= 3.0 - _PREC, np.where(trace >= -1.0 + _PREC, acos, np.pi - expansion), expansion)
    antisymmetric = 0.5 * np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                                    r[..., 1, 0] - r[..., 0, 1]], axis=-1)
    squared = np.sum(antisymmetric * antisymmetric, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = theta / np.sin(theta)
    t = np.where(theta >= _PREC, ratio, 1.0 + squared / 6.0 + squared * squared * 3.0 / 40.0)
    nominal = t[..., None] * antisymmetric
    return np.where((cos_value >= -1.0 + _PREC)[..., None], nominal, _singular(r, trace))


def kinematic_state(position: np.ndarray, rotation: np.ndarray, opening: np.ndarray | float) -> np.ndarray:
    """(..., 7) ``[x y z m, rx ry rz rad (rotation vector, log3), gripper opening fraction]``.

    Args:
        position: (..., 3) m, the TCP position in the base frame.
        rotation: (..., 3, 3) the TCP orientation in the base frame.
        opening: (...) gripper opening fraction [0 closed, 1 open].
    """
    position = np.asarray(position, dtype=np.float64)
    opening = np.broadcast_to(np.asarray(opening, dtype=np.float64), position.shape[:-1])
    return np.concatenate([position, log3(rotation), opening[..., None]], axis=-1)


def exp3(rotation_vector: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices of rotation vectors (..., 3) (Rodrigues; Taylor terms near 0), the inverse of
    :func:`log3` for angles below pi.

    Args:
        rotation_vector: (..., 3) axis * angle, rad.
    """
    v = np.asarray(rotation_vector, dtype=np.float64)
    theta2 = np.sum(v * v, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < _PREC
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    zero = np.zeros(v.shape[:-1])
    skew = np.stack([np.stack([zero, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], zero, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], zero], -1)], axis=-2)
    return np.eye(3) + a[..., None, None] * skew + b[..., None, None] * (skew @ skew)
