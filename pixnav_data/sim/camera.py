"""Pinhole camera geometry shared by the renderer, the goal sampler and the tracker.

Conventions (DESIGN §2, Habitat's): world Y up; the camera frame has +X right,
+Y up and looks along its -Z. ``yaw`` rotates about world +Y, positive turns
left (counter-clockwise seen from above), so at yaw 0 the camera looks along
world -Z and at yaw +90° along world -X. ``pitch`` rotates about the camera's
+X after the yaw, positive looks up. The camera-to-world rotation is
``R = Ry(yaw) @ Rx(pitch)``; a camera-frame vector ``d`` points along
``R @ d`` in the world.

``eye`` is always the camera position in the world: the agent's position plus
``camera_height`` along +Y, never the agent's feet.

Pixels: row r grows downwards, column c to the right. Integer pixel (r, c)
covers [r, r+1) x [c, c+1) in continuous pixel coordinates, so its centre is
``rc = (r + 0.5, c + 0.5)``; the image spans rows [0, H] and columns [0, W].
Intrinsics from the horizontal field of view: ``fx = (W/2) / tan(hfov/2)``,
square pixels ``fy = fx``, principal point at the image centre (W/2, H/2).
Depth is Habitat's: z-depth along the optical axis (not ray length), metres,
positive in front of the camera.

Shapes: N points or poses, H x W image, K = (3, 3) intrinsics, R (3, 3)
rotation, rc (N, 2) continuous (row, col) pixel coordinates.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ConfigError


def _check_image(height: int, width: int, hfov: float) -> None:
    """Reject a resolution or field of view no pinhole camera can have."""
    for name, v in (("height", height), ("width", width)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            raise ConfigError(name, f"must be a positive integer, got {v!r}")
    if not (isinstance(hfov, (int, float, np.floating)) and 0.0 < hfov < math.pi):
        raise ConfigError("hfov", f"must be in (0, pi) radians, got {hfov!r}")


def focal_length(width: int, hfov: float) -> float:
    """fx = fy in pixels for a horizontal field of view ``hfov`` (radians) over ``width`` columns."""
    return (width / 2.0) / math.tan(hfov / 2.0)


def intrinsics(height: int, width: int, hfov: float) -> np.ndarray:
    """The (3, 3) float64 matrix K = [[fx, 0, W/2], [0, fy, H/2], [0, 0, 1]], hfov in radians.

    K maps (x_right, y_down, z_forward) camera coordinates to (col, row, 1) pixel
    coordinates; the camera frame of this module has y up and looks along -z,
    which ``project`` converts before applying K.
    """
    _check_image(height, width, hfov)
    f = focal_length(width, hfov)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def rotation(yaw, pitch) -> np.ndarray:
    """Camera-to-world rotation Ry(yaw) @ Rx(pitch), radians; (3, 3) float64, or (N, 3, 3) for (N,) angles."""
    yaw = np.asarray(yaw, dtype=np.float64)
    pitch = np.asarray(pitch, dtype=np.float64)
    if not (np.isfinite(yaw).all() and np.isfinite(pitch).all()):
        raise ConfigError("yaw/pitch", "must be finite")
    if yaw.shape != pitch.shape:  # (equal shapes need no broadcast, which is slow for one pose)
        yaw, pitch = np.broadcast_arrays(yaw, pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    R = np.empty(yaw.shape + (3, 3))
    # Ry(yaw) @ Rx(pitch) written out: columns are the camera's right, up and backward axes.
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = cy, sy * sp, sy * cp
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = 0.0, cp, -sp
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sy, cy * sp, cy * cp
    return R


def ray_directions(height: int, width: int, hfov: float) -> np.ndarray:
    """Camera-frame directions through every pixel centre, (H, W, 3) float32.

    Each direction has z = -1 (not unit length), so a ray parameter t along it is
    the z-depth of the point reached: the renderer gets Habitat's depth straight
    from the hit distance, without a per-ray cosine.
    """
    _check_image(height, width, hfov)
    f = focal_length(width, hfov)
    cols = (np.arange(width) + 0.5 - width / 2.0) / f  # (W,) x right
    rows = -(np.arange(height) + 0.5 - height / 2.0) / f  # (H,) y up
    d = np.empty((height, width, 3), dtype=np.float32)
    d[..., 0] = cols[None, :]
    d[..., 1] = rows[:, None]
    d[..., 2] = -1.0
    return d


def check_points(name: str, a, shape_tail: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        raise ConfigError(name, f"must have shape (N, {', '.join(map(str, shape_tail))}), got {a.shape}")
    if not np.isfinite(a).all():
        raise ConfigError(name, "must be finite")
    return a


def check_eye(eye) -> np.ndarray:
    eye = np.asarray(eye, dtype=np.float64)
    if eye.shape != (3,) or not np.isfinite(eye).all():
        raise ConfigError("eye", f"must be a finite (3,) camera position, got shape {eye.shape}")
    return eye


def project(points, eye, yaw: float, pitch: float, height: int, width: int, hfov: float):
    """World points to continuous pixel coordinates.

    points (N, 3) world, eye (3,) camera position, yaw/pitch/hfov radians.
    Returns ``rc`` (N, 2) float64 (row, col) and ``z`` (N,) float64 z-depth;
    z > 0 is in front of the camera (rc is meaningless where z <= 0). A point
    is in the image when z > 0 and 0 <= row < H and 0 <= col < W.
    """
    _check_image(height, width, hfov)
    p = check_points("points", points, (3,))
    R = rotation(yaw, pitch)
    cam = (p - check_eye(eye)) @ R  # (N, 3) camera frame: rows of R^T (p - eye)
    z = -cam[:, 2]
    f = focal_length(width, hfov)
    with np.errstate(divide="ignore", invalid="ignore"):
        col = width / 2.0 + f * cam[:, 0] / z
        row = height / 2.0 - f * cam[:, 1] / z
    return np.stack([row, col], axis=1), z


def unproject(rc, depth, eye, yaw: float, pitch: float, height: int, width: int, hfov: float) -> np.ndarray:
    """Continuous pixel coordinates and z-depth back to world points, (N, 3) float64.

    rc (N, 2) (row, col) as ``project`` returns them; depth (N,) z-depth in
    metres (a depth-map value; 0 gives the eye itself). The inverse of ``project``.
    """
    _check_image(height, width, hfov)
    rc = check_points("rc", rc, (2,))
    depth = np.asarray(depth, dtype=np.float64)
    if depth.shape != (len(rc),) or not np.isfinite(depth).all():
        raise ConfigError("depth", f"must be a finite ({len(rc)},) array, got shape {depth.shape}")
    f = focal_length(width, hfov)
    cam = np.empty((len(rc), 3))
    cam[:, 0] = (rc[:, 1] - width / 2.0) / f * depth
    cam[:, 1] = -(rc[:, 0] - height / 2.0) / f * depth
    cam[:, 2] = -depth
    return cam @ rotation(yaw, pitch).T + check_eye(eye)
