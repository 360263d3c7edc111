"""What-if variants of a planned site, and their ranking by effect.

A variant is one mapping of the site file's ``what_if`` list, with a ``name`` and one change:

- ``drop_cameras: [cam03, ...]``: the cameras are not installed;
- ``cameras: [...]`` with ``focal_scale: s`` (another lens: focal lengths times ``s``, same
  sensor, principal point and distortion) and/or ``resolution_scale: s`` (another sensor of the
  same field of view: :meth:`cdpr_calib.camera_model.CameraModel.scaled`);
- ``move_stereo_pair: {index: j, translate_m: [dx, dy, dz]}`` (base frame) or
  ``{index: j, along_axis_m: d}`` (both cameras along their mean optical axis, + forward);
- ``add_fixed_board: {like: BOARD, name: NEW, center_base_m: [x, y, z], yaw_deg: a}``: one
  more surveyed board of the same design as ``BOARD`` (``size_scale`` optional: squares and
  markers times it), lying flat face up (``normal_base`` optional: the printed side's
  normal), new marker ids after every other board's of its dictionary.

A ``resolution_scale`` also scales the camera's detectability thresholds in pixels
(:attr:`cdpr_datasets.site_plan.SitePlan.detect_scale`); the corner noise stays the site's in
pixels.

Every variant is planned like the site itself (its own calibration view plan: the views
follow the cameras) and compared on the summary figures of :func:`plan_metrics`.
"""

from __future__ import annotations

import copy
from dataclasses import replace
from typing import Any

import numpy as np

from cdpr_calib.rig_io import Rig
from cdpr_calib.targets import FixedBoard, Targets
from cdpr_datasets.site_plan import SitePlan, SitePlanError
from cdpr_datasets.site_presets import _board_pose_facing

CHANGE_KEYS = ("drop_cameras", "cameras", "move_stereo_pair", "add_fixed_board")


def _err(where: str, msg: str) -> SitePlanError:
    return SitePlanError(f"{where}: {msg}")


def _names(v: Any, where: str, rig: Rig) -> list[str]:
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        raise _err(where, "must be a non-empty list of camera names")
    unknown = [x for x in v if x not in rig.names]
    if unknown:
        raise _err(where, f"unknown camera(s) {unknown}; cameras: {rig.names}")
    return list(v)


def apply_variant(plan: SitePlan, spec: dict[str, Any], where: str) -> SitePlan:
    """The site changed by one what-if mapping (see the module docstring); ``where`` names
    it in errors (``file: what_if[2]``)."""
    changes = [k for k in CHANGE_KEYS if k in spec]
    unknown = sorted(set(spec) - {"name", "focal_scale", "resolution_scale", *CHANGE_KEYS})
    if unknown:
        raise _err(where, f"unknown field(s) {unknown}")
    if len(changes) != 1:
        raise _err(where, f"needs exactly one of {list(CHANGE_KEYS)}, got {changes}")
    out = copy.copy(plan)
    rig = plan.rig
    key = changes[0]
    if key == "drop_cameras":
        drop = set(_names(spec[key], f"{where}.drop_cameras", rig))
        cams = [c for c in rig.cameras if c.name not in drop]
        if not any(c.role == "pose" for c in cams):
            raise _err(where, "dropping these cameras leaves no pose camera")
        out.rig = Rig(cams, dict(rig.metadata))
    elif key == "cameras":
        names = set(_names(spec[key], f"{where}.cameras", rig))
        fs = spec.get("focal_scale", 1.0)
        rs = spec.get("resolution_scale", 1.0)
        for k, v in (("focal_scale", fs), ("resolution_scale", rs)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise _err(f"{where}.{k}", f"must be a number > 0, got {v!r}")
        if fs == 1.0 and rs == 1.0:
            raise _err(where, "'cameras' needs focal_scale or resolution_scale")
        cams = []
        out.detect_scale = dict(plan.detect_scale)
        for c in rig.cameras:
            if c.name in names:
                out.detect_scale[c.name] = plan.detect_factor(c.name) * float(rs)
                K = c.K.copy()
                K[0, 0] *= fs
                K[1, 1] *= fs
                K[0, 1] *= fs
                c = replace(c, K=K, cov_T_base_cam=None, cov_intrinsics=None,
                            extra=dict(c.extra))
                if rs != 1.0:
                    c = c.scaled(float(rs))
            cams.append(c)
        out.rig = Rig(cams, dict(rig.metadata))
    elif key == "move_stereo_pair":
        m = spec[key]
        if not isinstance(m, dict) or "index" not in m:
            raise _err(f"{where}.move_stereo_pair", "must be a mapping with 'index'")
        pairs = rig.stereo_pairs()
        j = m["index"]
        if j not in pairs:
            raise _err(f"{where}.move_stereo_pair.index",
                       f"no stereo pair {j!r}; pairs: {sorted(pairs)}")
        left, right = pairs[j]
        if "translate_m" in m:
            d = np.asarray(m["translate_m"], float)
            if d.shape != (3,):
                raise _err(f"{where}.move_stereo_pair.translate_m", "must be 3 numbers")
        elif "along_axis_m" in m:
            ax = left.T_base_cam[:3, 2] + right.T_base_cam[:3, 2]
            d = float(m["along_axis_m"]) * ax / np.linalg.norm(ax)
        else:
            raise _err(f"{where}.move_stereo_pair", "needs translate_m or along_axis_m")
        cams = []
        for c in rig.cameras:
            if c.name in (left.name, right.name):
                T = c.T_base_cam.copy()
                T[:3, 3] += d
                c = replace(c, T_base_cam=T, cov_T_base_cam=None, cov_intrinsics=None,
                            extra=dict(c.extra))
            cams.append(c)
        out.rig = Rig(cams, dict(rig.metadata))
    else:
        out.targets = _add_board(plan.targets, spec[key], f"{where}.add_fixed_board")
    return out


def _add_board(targets: Targets, m: Any, where: str) -> Targets:
    if not isinstance(m, dict):
        raise _err(where, "must be a mapping")
    like = m.get("like")
    names = [b.name for b in targets.boards]
    if like not in names:
        raise _err(f"{where}.like", f"unknown board {like!r}; boards: {names}")
    name = m.get("name")
    if not isinstance(name, str) or not name or name in names:
        raise _err(f"{where}.name", f"must be a new board name, got {name!r}")
    try:
        c = np.asarray(m.get("center_base_m"), float)
        normal = np.asarray(m.get("normal_base", [0.0, 0.0, 1.0]), float)
    except (TypeError, ValueError):
        raise _err(where, "center_base_m and normal_base must be 3 numbers") from None
    if c.shape != (3,) or normal.shape != (3,):
        raise _err(where, "center_base_m and normal_base must be 3 numbers")
    yaw = np.radians(float(m.get("yaw_deg", 0.0)))
    ref = targets.board(like)
    first = max(b.first_marker_id + b.n_markers for b in targets.boards
                if b.dictionary == ref.dictionary)
    k = m.get("size_scale", 1.0)
    if isinstance(k, bool) or not isinstance(k, (int, float)) or not k > 0:
        raise _err(f"{where}.size_scale", f"must be a number > 0, got {k!r}")
    spec = replace(ref, name=name, first_marker_id=first, square_m=ref.square_m * k,
                   marker_m=ref.marker_m * k)
    x_dir = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    if abs(float(x_dir @ normal)) > 0.99 * np.linalg.norm(normal):
        x_dir = np.array([0.0, 0.0, 1.0])
    T = _board_pose_facing(c, normal, x_dir, spec.size_m)
    return Targets([*targets.boards, spec], list(targets.platform),
                   [*targets.fixed, FixedBoard(name, T)])


METRICS = (
    ("calib_rotation_median_deg", "calibration rotation, median over cameras (deg)"),
    ("calib_translation_median_mm", "calibration translation, median over cameras (mm)"),
    ("pose_translation_p90_mm", "pose translation, 90th percentile over the workspace (mm)"),
    ("pose_rotation_p90_deg", "pose rotation, 90th percentile over the workspace (deg)"),
    ("pose_total_translation_p90_mm",
     "pose translation with the calibration's error, 90th percentile (mm)"),
    ("tangent_p90_deg", "cable tangent, 90th percentile over poses and cables (deg)"),
    ("pose_coverage", "share of feasible poses with >= 2 cameras on the target"),
    ("tangent_coverage", "share of (pose, cable) with a tangent measurement"),
)
"""Summary figures compared between variants: sigmas (smaller is better) and coverages
(larger is better)."""


def effect(base: dict[str, float], variant: dict[str, float]) -> tuple[float, str]:
    """Effect of a variant: the largest relative change over :data:`METRICS` (sigmas:
    ``variant / base - 1``; coverages: ``base / variant - 1``, so positive is worse for
    both), and the metric it is on. A lost coverage (0) counts as +inf."""
    best, which = 0.0, ""
    for key, _ in METRICS:
        b, v = base.get(key, np.nan), variant.get(key, np.nan)
        if not (np.isfinite(b) and np.isfinite(v)):
            continue
        if key.endswith("coverage"):
            e = np.inf if v <= 0 < b else (b / v - 1.0 if v > 0 else 0.0)
        else:
            e = v / b - 1.0 if b > 0 else 0.0
        if abs(e) > abs(best):
            best, which = float(e), key
    return best, which
