"""Corner observations and the rigid bodies that carry the boards, as the solver sees them.

A *detection* is what one camera saw of one board in one frame: corner ids and their pixels
(OpenCV convention). The boards are carried by *bodies*:

- the base itself (fixed surveyed boards, ``T_base_board`` known: they fix the gauge),
- the platform in a given frame (boards at known ``T_platform_board``; pose unknown per frame),
- a free hand-carried board in a given frame (pose unknown per frame).

:class:`TargetLayout` is the solver-side view of ``targets.yaml`` (corner coordinates of every
board in its own frame, plus where fixed and platform boards sit), so the solver does not
depend on how the targets file is parsed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from cdpr_core.types import FloatArray, IntArray

BASE_BODY: tuple[str, ...] = ("base",)
BodyKey = tuple[str, ...]
SURVEYED = "surveyed"
"""First element of the body key ``("surveyed", board)`` of a fixed board whose pose is a
variable of the bundle adjustment (a survey with an uncertainty, or none in relative mode)."""


def is_fixed_body(body: BodyKey) -> bool:
    """Whether ``body`` stands still in the base frame: the base (fixed boards with an exact
    survey) or a fixed board whose pose is a variable (``("surveyed", board)``)."""
    return body == BASE_BODY or body[0] == SURVEYED


@dataclass(frozen=True)
class BoardDetection:
    """Corners of one board seen by one camera in one frame.

    Attributes
    ----------
    camera : str
        Camera name (``cam00`` ...).
    frame_id : int
        Frame the image belongs to.
    board : str
        Board name as in ``targets.yaml``.
    corner_ids : (n,) int
        Indices into the board's corner list (OpenCV's ChArUco corner ids).
    pixels : (n, 2) float
        Corner positions [px], OpenCV convention.
    n_views : int
        Identical views merged into this one (:func:`merge_static_detections`,
        :func:`merge_still_platform`): 1 for a single image. The detector's bias on a
        repeated view does not average out over its copies.
    """

    camera: str
    frame_id: int
    board: str
    corner_ids: IntArray
    pixels: FloatArray
    n_views: int = 1


@dataclass
class TargetLayout:
    """Board geometry needed by the solver.

    Attributes
    ----------
    board_points : dict[str, (m, 3)]
        Corner coordinates of each board in its own frame [m], row = corner id.
    fixed : dict[str, (4, 4)]
        ``T_base_board`` of the surveyed fixed boards.
    platform : dict[str, (4, 4)]
        ``T_platform_board`` of the boards mounted on the platform.
    survey_sigma : dict[str, float | None]
        Fixed boards whose pose is a variable of the bundle adjustment (own body
        ``("surveyed", board)``, board frame = body frame): the value is the survey's 1-sigma
        per corner [m], or ``None`` for a board whose survey is not used (relative mode).
        Fixed boards not listed are exact (part of the base body).
    survey_corners : dict[str, (k,) int]
        Ids of the corners that were surveyed, for the boards of ``survey_sigma`` whose
        survey did not take all corners.
    """

    board_points: dict[str, FloatArray]
    fixed: dict[str, FloatArray] = field(default_factory=dict)
    platform: dict[str, FloatArray] = field(default_factory=dict)
    survey_sigma: dict[str, float | None] = field(default_factory=dict)
    survey_corners: dict[str, IntArray] = field(default_factory=dict)

    def body_of(self, board: str, frame_id: int) -> tuple[BodyKey, FloatArray]:
        """Return the body carrying ``board`` in ``frame_id`` and ``T_body_board`` (4, 4)."""
        if board in self.survey_sigma:
            return (SURVEYED, board), np.eye(4)
        if board in self.fixed:
            return BASE_BODY, self.fixed[board]
        if board in self.platform:
            return ("platform", str(frame_id)), self.platform[board]
        return ("board", board, str(frame_id)), np.eye(4)

    def points_body(self, det: BoardDetection) -> tuple[BodyKey, FloatArray]:
        """Body of a detection and its corners in the body frame (n, 3) [m]."""
        pts = self.board_points[det.board][det.corner_ids]
        body, T_body_board = self.body_of(det.board, det.frame_id)
        return body, pts @ T_body_board[:3, :3].T + T_body_board[:3, 3]


def _median_view(camera: str, frame_id: int, board: str, ds: list[BoardDetection]
                 ) -> BoardDetection:
    """One detection of ``board`` in ``camera`` standing for the repeated views ``ds``: every
    corner id seen in any of them, at the median of its pixels (px)."""
    ids = np.unique(np.concatenate([d.corner_ids for d in ds]))
    px = np.empty((len(ids), 2))
    for k, cid in enumerate(ids):
        sel = [d.pixels[d.corner_ids == cid][0] for d in ds if np.any(d.corner_ids == cid)]
        px[k] = np.median(np.asarray(sel), axis=0)
    return BoardDetection(camera, frame_id, board, ids.astype(np.int64), px,
                          n_views=sum(d.n_views for d in ds))  # fmt: skip


def body_label(body: BodyKey) -> str:
    """Human-readable name of a body (``base``, ``platform@12``, ``board3@12``)."""
    if body == BASE_BODY:
        return "base"
    if body[0] == SURVEYED:
        return f"{body[1]} (surveyed)"
    if body[0] == "platform":
        return f"platform@{body[1]}"
    return f"{body[1]}@{body[2]}"


def merge_static_detections(
    detections: list[BoardDetection], layout: TargetLayout
) -> list[BoardDetection]:
    """Merge the repeated views of a fixed board by a static camera into one detection.

    A fixed camera sees a fixed board identically in every frame: the frames differ only by
    image noise, while whatever bias the detector has on that view repeats. Counting every
    frame as an independent measurement would make the base anchoring look ``sqrt(n)`` times
    more certain than it is. The merged detection holds, per corner, the median pixel over the
    frames that saw it (robust to a frame's outlier) and counts as one view. It keeps the
    first frame id.
    """
    merged: dict[tuple[str, str], list[BoardDetection]] = {}
    out: list[BoardDetection] = []
    for d in detections:
        if d.board in layout.fixed:
            merged.setdefault((d.camera, d.board), []).append(d)
        else:
            out.append(d)
    for (cam, board), ds in merged.items():
        if len(ds) == 1:
            out.append(ds[0])
            continue
        out.append(_median_view(cam, min(d.frame_id for d in ds), board, ds))
    return out


def merge_still_platform(
    detections: list[BoardDetection], layout: TargetLayout, tol_px: float = 0.25
) -> list[BoardDetection]:
    """Merge the frames in which the platform did not move into one platform pose.

    A calibration set holds the platform still (e.g. at home) while the carried board is
    moved: every static camera then sees the platform identically in those frames, and, as
    for the fixed boards (:func:`merge_static_detections`), whatever bias the detector has on
    that view repeats. Counted frame by frame, a single view's bias got the weight of ~160
    views on a rendered set (its extrinsic ``nees_mean`` was 20). Two frames show the same
    platform pose when they share a camera that sees the platform in both, and in every such
    camera all the common corners are within ``tol_px``. Frames are grouped greedily in frame
    order against the first frame of each group; the detections of a group are merged per
    camera and board (per corner, the median pixel) under the group's first frame id, so the
    group is one platform body.
    """
    plat = [d for d in detections if d.board in layout.platform]
    if not plat:
        return list(detections)
    others = [d for d in detections if d.board not in layout.platform]
    by_frame: dict[int, dict[str, dict[tuple[str, int], FloatArray]]] = {}
    for d in plat:
        cams = by_frame.setdefault(d.frame_id, {})
        seen = cams.setdefault(d.camera, {})
        for cid, uv in zip(d.corner_ids, d.pixels, strict=True):
            seen[(d.board, int(cid))] = uv

    def same(fa: int, fb: int) -> bool:
        shared = 0
        for cam, pa in by_frame[fa].items():
            pb = by_frame[fb].get(cam)
            if pb is None:
                continue
            common = pa.keys() & pb.keys()
            if not common:
                continue
            d = max(float(np.linalg.norm(pa[k] - pb[k])) for k in common)
            if d > tol_px:
                return False
            shared += len(common) >= 4
        return shared > 0

    leaders: list[int] = []
    group_of: dict[int, int] = {}
    for f in sorted(by_frame):
        for lead in leaders:
            if same(lead, f):
                group_of[f] = lead
                break
        else:
            leaders.append(f)
            group_of[f] = f
    merged: dict[tuple[int, str, str], list[BoardDetection]] = {}
    for d in plat:
        merged.setdefault((group_of[d.frame_id], d.camera, d.board), []).append(d)
    out = others
    for (lead, cam, board), ds in merged.items():
        one = len(ds) == 1
        out.append(replace(ds[0], frame_id=lead) if one else _median_view(cam, lead, board, ds))
    return out
