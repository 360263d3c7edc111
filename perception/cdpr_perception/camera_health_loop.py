"""The camera health monitor in the perception loop: exclude a moved camera from the pose.

:func:`apply_health` takes one frame's measurement and the corners its pose was fused from
(``FrameExtras.fused_corners``), updates the :class:`cdpr_calib.camera_health.
CameraHealthMonitor`, and when the monitor excludes a camera that the fusion used, fuses the
pose again without it and marks the measurement degraded (``Measurement.degraded_cameras``,
the camera's diagnostics message), so that the servo knows the pose comes from fewer cameras.
"""

from __future__ import annotations

from cdpr_calib.camera_health import CameraHealthMonitor, HealthStatus
from cdpr_perception.measurement import Measurement
from cdpr_perception.observations import CameraCorners
from cdpr_perception.pose_fusion import PoseFusion


def mark_degraded(m: Measurement, excluded: list[str]) -> None:
    """Mark the cameras ``excluded`` by the health monitor in a measurement."""
    m.degraded_cameras = list(excluded)
    for d in m.cameras:
        if d.camera in excluded:
            d.message = (d.message + "; " if d.message else "") + \
                "excluded: moved against the rig, being re-estimated"


def apply_health(monitor: CameraHealthMonitor, names: list[str], fusion: PoseFusion,
                 m: Measurement, corners: list[CameraCorners], time_s: float,
                 frame_id: int) -> HealthStatus:
    """Update ``monitor`` with one frame and apply its verdict to ``m`` (in place).

    Parameters
    ----------
    monitor : the health monitor of the pose cameras ``names``.
    names : pose camera names; ``CameraCorners.cam_index`` indexes it (and ``fusion``'s cameras).
    fusion : the pose fusion of those cameras (used to fuse again without excluded cameras).
    m : the frame's measurement (pose, covariance, diagnostics), modified.
    corners : the corners the pose was fused from.
    time_s, frame_id : time [s] and id of the frame.
    """
    st = monitor.update(frame_id, time_s, m.T_base_platform if m.pose_valid else None,
                        {names[o.cam_index]: (o.p_platform, o.uv) for o in corners})
    used = {names[o.cam_index] for o in corners}
    if st.excluded and used & set(st.excluded) and m.T_base_platform is not None:
        keep = [o for o in corners if names[o.cam_index] not in st.excluded]
        if sum(o.n for o in keep) >= 4:
            f = fusion.fuse(keep, m.T_base_platform if st.T_base_platform is None
                            else st.T_base_platform)
            m.T_base_platform, m.cov_pose = f.T_base_platform, f.cov_pose
        else:
            m.T_base_platform, m.cov_pose = None, None
    if st.excluded:
        mark_degraded(m, st.excluded)
    return st


__all__ = ["apply_health", "mark_degraded"]
