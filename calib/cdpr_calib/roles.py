"""Camera roles inferred from what each calibrated camera sees, when nobody gave them.

A *pose* camera watches the platform; a *stereo* camera is one side of a pair that watches a
cable's first metres by its drawing point A_i. After the bundle adjustment the cameras' poses
are known, and the robot file gives the drawing points and the platform's home pose, so:

- a camera that saw a platform board during the calibration is a pose camera;
- a camera that never saw the platform and sees the first metres of a cable
  (:data:`SEGMENT_M` from A_i toward the platform's attachment point at the home pose, a
  straight-line approximation; every sampled point in front of the camera, within
  :data:`MAX_RANGE_M` and inside the image) is a stereo candidate, and two candidates that see
  a common cable, within :data:`MAX_BASELINE_M` of each other and with optical axes within
  :data:`MAX_AXIS_ANGLE_DEG`, form a pair (closest first; indexed by their first cable;
  ``left`` is the camera whose partner lies on the positive side of its baseline axis);
- anything else stays a pose camera.

The result is always reported as a warning naming every inferred role, so that a wrong guess
is seen; ``--roles`` overrides it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from cdpr_core.types import FloatArray

from .projection import intrinsics_to_K_dist
from .yaml_io import load_yaml_file

SEGMENT_M = (0.2, 2.0)
"""The part of a cable a stereo pair watches, m from A_i."""
MAX_RANGE_M = 6.0
"""A cable segment further than this from a camera is not what the camera is for."""
MARGIN = 0.05
"""Fraction of the image size kept free at the borders."""
MAX_BASELINE_M = 1.5
"""Two cameras further apart than this are not one stereo pair."""
MAX_AXIS_ANGLE_DEG = 30.0
"""Two cameras whose optical axes differ by more than this are not one stereo pair."""


class RobotGeometryError(ValueError):
    """The robot file lacks what the inference needs (the message names the field)."""


def cable_starts(robot_yaml: str | Path) -> tuple[FloatArray, FloatArray]:
    """Drawing points A_i (k, 3) and unit directions (k, 3) toward the platform's attachment
    points B_i at the home pose, base frame, from ``robot.yaml`` (``cables[*].A_base``,
    ``cables[*].B_platform``, ``home_pose.position_m``, ``home_pose.rotvec_rad``)."""
    data: Any = load_yaml_file(robot_yaml, "robot file", RobotGeometryError)
    try:
        A = np.array([c["A_base"] for c in data["cables"]], dtype=float)
        B = np.array([c["B_platform"] for c in data["cables"]], dtype=float)
        p = np.asarray(data["home_pose"]["position_m"], dtype=float)
        R = Rotation.from_rotvec(np.asarray(data["home_pose"]["rotvec_rad"], dtype=float))
    except (TypeError, KeyError, ValueError) as exc:
        raise RobotGeometryError(f"{robot_yaml}: cables[*].A_base/B_platform and home_pose "
                                 f"needed to infer camera roles ({exc})") from None
    d = R.apply(B) + p - A
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return A, d / np.where(n > 0, n, 1.0)


def sees_segment(T_base_cam: FloatArray, intrinsics: FloatArray, resolution: tuple[int, int],
                 A: FloatArray, d: FloatArray, n: int = 10) -> bool:
    """Whether the whole segment ``A + s d``, ``s`` in :data:`SEGMENT_M`, is in front of the
    camera, within :data:`MAX_RANGE_M` and inside the image (pinhole projection)."""
    s = np.linspace(*SEGMENT_M, n)
    P = A[None, :] + s[:, None] * d[None, :]
    T = np.linalg.inv(T_base_cam)
    Pc = P @ T[:3, :3].T + T[:3, 3]
    if np.any(Pc[:, 2] <= 0.1) or np.any(np.linalg.norm(Pc, axis=1) > MAX_RANGE_M):
        return False
    K, _ = intrinsics_to_K_dist(intrinsics)
    uv = Pc @ K.T
    uv = uv[:, :2] / uv[:, 2:]
    w, h = resolution
    return bool(np.all((uv[:, 0] >= MARGIN * w) & (uv[:, 0] <= (1 - MARGIN) * w)
                       & (uv[:, 1] >= MARGIN * h) & (uv[:, 1] <= (1 - MARGIN) * h)))


def infer_roles(
    cameras: list[str],
    T_base_cam: dict[str, FloatArray],
    intrinsics: dict[str, FloatArray],
    resolution: dict[str, tuple[int, int]],
    A_base: FloatArray,
    d_base: FloatArray,
    saw_platform: set[str],
) -> tuple[dict[str, tuple[str, dict[str, Any] | None]], list[str]]:
    """Roles of ``cameras`` and the reasons, one line per camera.

    Parameters
    ----------
    T_base_cam, intrinsics, resolution : per camera, calibrated (base frame, m; (9,); (w, h)).
    A_base, d_base : (k, 3) drawing points and cable directions (:func:`cable_starts`).
    saw_platform : cameras that detected a platform board in the calibration.

    Returns
    -------
    roles : camera -> (role, pair or None)
    reasons : list[str]
    """
    roles: dict[str, tuple[str, dict[str, Any] | None]] = {}
    reasons: list[str] = []
    seen: dict[str, frozenset[int]] = {}
    for c in cameras:
        if c in saw_platform:
            roles[c] = ("pose", None)
            reasons.append(f"{c}: pose (saw the platform target)")
            continue
        cab = frozenset(i for i in range(len(A_base))
                        if sees_segment(T_base_cam[c], intrinsics[c], resolution[c], A_base[i],
                                        d_base[i]))
        if cab:
            seen[c] = cab
    # pair candidates that see a common cable, closest first
    pairs: list[tuple[str, str]] = []
    free = set(seen)
    def axis_angle_deg(a: str, b: str) -> float:
        cos = float(T_base_cam[a][:3, 2] @ T_base_cam[b][:3, 2])
        return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))

    cand = sorted(
        (dist, a, b) for a in seen for b in seen if a < b and seen[a] & seen[b]
        if (dist := float(np.linalg.norm(T_base_cam[a][:3, 3] - T_base_cam[b][:3, 3])))
        <= MAX_BASELINE_M and axis_angle_deg(a, b) <= MAX_AXIS_ANGLE_DEG)
    for _, a, b in cand:
        if a in free and b in free:
            pairs.append((a, b))
            free -= {a, b}
    pairs.sort(key=lambda ab: min(seen[ab[0]] & seen[ab[1]]))
    for index, (a, b) in enumerate(pairs):
        delta = (np.linalg.inv(T_base_cam[a]) @ T_base_cam[b])[:3, 3]
        axis = 0 if abs(delta[0]) >= abs(delta[1]) else 1
        left, right = (a, b) if delta[axis] > 0 else (b, a)
        cables = sorted(seen[a] & seen[b])
        for cam, side, other in ((left, "left", right), (right, "right", left)):
            roles[cam] = ("stereo", {"index": index, "side": side})
            reasons.append(f"{cam}: stereo pair {index} {side} (never saw the platform; sees "
                           f"the first metres of cable(s) {cables} with {other})")
    for c in cameras:
        if c not in roles:
            roles[c] = ("pose", None)
            why = ("sees a cable but no partner camera does" if c in seen else
                   "saw neither the platform nor a cable's first metres")
            reasons.append(f"{c}: pose ({why})")
    return roles, reasons
