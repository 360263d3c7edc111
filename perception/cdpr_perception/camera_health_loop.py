"""The camera health monitor in the perception loop: exclude a moved camera from the pose.

:func:`apply_health` takes one frame's measurement and the corners its pose was fused from
(``FrameExtras.fused_corners``), updates the :class:`cdpr_calib.camera_health.
CameraHealthMonitor`, and when the monitor excludes a camera that the fusion used, fuses the
pose again without it and marks the measurement degraded (``Measurement.degraded_cameras``,
the camera's diagnostics message), so that the servo knows the pose comes from fewer cameras.
"""

from __future__ import annotations

from collections.abc import Sequence

from cdpr_calib.camera_health import CameraHealthMonitor, HealthOptions, HealthStatus
from cdpr_calib.camera_model import CameraModel
from cdpr_calib.projection import K_dist_to_intrinsics
from cdpr_calib.rig_io import Rig
from cdpr_core.geometry import cov_body_from_base
from cdpr_perception.measurement import Measurement
from cdpr_perception.observations import CameraCorners
from cdpr_perception.pose_fusion import PoseFusion


def monitor_for(rig: Rig | Sequence[CameraModel], names: list[str], sigma_px: float,
                options: HealthOptions | None = None) -> CameraHealthMonitor:
    """A :class:`CameraHealthMonitor` for the pose cameras ``names`` of ``rig`` (a rig or its
    cameras; corner noise: the refinement's per-camera estimate when the rig carries one,
    else ``sigma_px``)."""
    by_name = {c.name: c for c in (rig.cameras if isinstance(rig, Rig) else rig)}
    cams = {}
    for n in names:
        c = by_name[n]
        cams[n] = {
            "T_base_cam": c.T_base_cam, "intrinsics": K_dist_to_intrinsics(c.K, c.dist),
            "cov_T_base_cam_right": None if c.cov_T_base_cam is None
            else cov_body_from_base(c.T_base_cam, c.cov_T_base_cam),
            "sigma_px": float(c.extra.get("refinement", {}).get("sigma_px", sigma_px)),
        }
    return CameraHealthMonitor(cams, options)


def mark_degraded(m: Measurement, excluded: list[str]) -> None:
    """Mark the cameras ``excluded`` by the health monitor in a measurement."""
    m.degraded_cameras = list(excluded)
    for d in m.cameras:
        if d.camera in excluded:
            d.message = (d.message + "; " if d.message else "") + \
                "excluded: moved against the rig, being re-estimated"


def apply_health(monitor: CameraHealthMonitor, names: list[str], fusion: PoseFusion,
                 m: Measurement, corners: list[CameraCorners], time_s: float,
                 frame_id: int, monitor_corners: list[CameraCorners] | None = None
                 ) -> HealthStatus:  # fmt: skip
    """Update ``monitor`` with one frame and apply its verdict to ``m`` (in place).

    Parameters
    ----------
    monitor : the health monitor of the pose cameras ``names``.
    names : pose camera names; ``CameraCorners.cam_index`` indexes it (and ``fusion``'s cameras).
    fusion : the pose fusion of those cameras (used to fuse again without excluded cameras).
    m : the frame's measurement (pose, covariance, diagnostics), modified.
    corners : the corners the pose was fused from.
    time_s, frame_id : time [s] and id of the frame.
    monitor_corners : the corners the monitor tests (default ``corners``): all that each
        camera detected, also those the pose's outlier rejection left out (a camera moved by
        a few pixels loses its corners there, frame after frame, without being reported).
    """
    seen = corners if monitor_corners is None else monitor_corners
    st = monitor.update(frame_id, time_s, m.T_base_platform if m.pose_valid else None,
                        {names[o.cam_index]: (o.p_platform, o.uv) for o in seen})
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


__all__ = ["apply_health", "mark_degraded", "monitor_for"]
