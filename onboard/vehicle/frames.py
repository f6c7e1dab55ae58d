"""ENU/FLU ↔ NED/FRD: the one place where the mission's frames meet PX4's.

World: ENU (x east, y north, z up) ↔ NED (x north, y east, z down). Body: FLU (x forward,
y left, z up) ↔ FRD (x forward, y right, z down). Used by the vehicle link, the
attitude-level law (:mod:`onboard.control.fbl.quadrotor`) and the vehicle emulator. Vectors
(..., 3); rotations as 3×3 matrices or quaternions (w, x, y, z).
"""

from __future__ import annotations

import math

import numpy as np

EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius

ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # symmetric: its own inverse
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


ned_to_enu = enu_to_ned  # the swap is its own inverse


def rotation_enu_flu_to_ned_frd(R_enu_flu: np.ndarray) -> np.ndarray:
    """R_ned_frd = P · R_enu_flu · B (P: ENU→NED, B: FRD→FLU)."""
    return ENU_TO_NED @ R_enu_flu @ FLU_TO_FRD


rotation_ned_frd_to_enu_flu = rotation_enu_flu_to_ned_frd  # the same map both ways


def quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation matrix (3, 3), by Shepperd's method
    (the largest of w, x, y, z first, as SciPy's ``Rotation.from_matrix``, which gives the
    same numbers). Written out because the emulator and the link convert every telemetry
    message, and SciPy's per-call overhead (about 0.1 ms) was a tenth of the emulator's time."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    trace = r00 + r11 + r22
    largest = max(r00, r11, r22, trace)
    if largest == trace:
        w, x, y, z = 1.0 + trace, r21 - r12, r02 - r20, r10 - r01
    elif largest == r00:
        w, x, y, z = r21 - r12, 1.0 - trace + 2.0 * r00, r10 + r01, r20 + r02
    elif largest == r11:
        w, x, y, z = r02 - r20, r01 + r10, 1.0 - trace + 2.0 * r11, r21 + r12
    else:
        w, x, y, z = r10 - r01, r02 + r20, r12 + r21, 1.0 - trace + 2.0 * r22
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return np.array([w / n, x / n, y / n, z / n])


def rotation_from_wxyz(q: np.ndarray) -> np.ndarray:
    """The rotation matrix (3, 3) of a quaternion (w, x, y, z), normalised first."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """Heading: ENU yaw (from east, counter-clockwise) → NED yaw (from north, clockwise)."""
    return float(np.arctan2(np.cos(yaw_enu_rad), np.sin(yaw_enu_rad)))


yaw_ned_to_enu = yaw_enu_to_ned  # π/2 − yaw both ways


# The downward camera's mount: columns are the camera axes (OpenCV: x right, y down, z forward)
# in the body frame (FLU): camera x = body −y, camera y = body −x, camera z = body −z.
R_BODY_CAM = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def body_pose(p_world: np.ndarray, R_world_body: np.ndarray) -> np.ndarray:
    """T_world_body (4, 4) of a body at p (3,) with attitude R (3, 3), ENU/FLU: also the pose of
    the SITL drone's LiDAR, which sits at the body origin with the body's axes."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_world_body, p_world
    return T


def camera_pose(p_world: np.ndarray, R_world_body: np.ndarray) -> np.ndarray:
    """T_world_cam (4, 4) of the downward camera for a body at p (3,) with attitude R (3, 3), ENU/FLU."""
    return body_pose(p_world, R_world_body @ R_BODY_CAM)


def geodetic_of(origin: tuple[float, float, float], p_enu_m: np.ndarray) -> tuple[float, float, float]:
    """(lat °, lon °, alt m) of ENU point ``p_enu_m`` (3,) relative to ``origin`` (lat °, lon °,
    alt m): the flat-earth (equirectangular) map, good to millimetres over a mission's metres."""
    lat0, lon0, alt0 = origin
    lat = lat0 + math.degrees(p_enu_m[1] / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(p_enu_m[0] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 + float(p_enu_m[2])


def enu_of(origin: tuple[float, float, float], lat: float, lon: float, alt: float) -> np.ndarray:
    """ENU point (3,), m, of (lat °, lon °, alt m) relative to ``origin``: :func:`geodetic_of`'s inverse."""
    lat0, lon0, alt0 = origin
    north = math.radians(lat - lat0) * EARTH_RADIUS_M
    east = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return np.array([east, north, alt - alt0])


def attitude_with_thrust_axis(zx: float, zy: float, zz: float, yaw_rad: float) -> np.ndarray:
    """The attitude (body FLU → world ENU, (3, 3)) whose body z axis is the unit vector
    (zx, zy, zz) and whose heading is ``yaw_rad`` (from east, counter-clockwise): y_b = z_b × x_c
    with x_c the heading's direction, x_b = y_b × z_b. Scalar arithmetic (it runs at every
    physics step of the emulator)."""
    cx, cy = math.cos(yaw_rad), math.sin(yaw_rad)
    yx, yy, yz = -zz * cy, zz * cx, zx * cy - zy * cx
    n = math.sqrt(yx * yx + yy * yy + yz * yz)
    yx, yy, yz = yx / n, yy / n, yz / n
    return np.array([[yy * zz - yz * zy, yx, zx],
                     [yz * zx - yx * zz, yy, zy],
                     [yx * zy - yy * zx, yz, zz]])


def euler_zyx_deg(R_ned_frd: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in degrees of a rotation body FRD → world NED, Z-Y-X (yaw, then
    pitch, then roll): the angles MAVSDK's ``offboard.set_attitude`` takes."""
    R = np.asarray(R_ned_frd, float)
    roll = math.atan2(R[2, 1], R[2, 2])
    pitch = -math.asin(min(max(R[2, 0], -1.0), 1.0))
    yaw = math.atan2(R[1, 0], R[0, 0])
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)
