"""Detection of the platform target's ChArUco boards in a pose camera, with ROI tracking.

Full search runs ``cv2.aruco.ArucoDetector`` on the whole image; tracking mode crops the
region where the target is predicted from the previous pose (projection of its corners plus a
margin) and falls back to a full search when too few corners are found there. ChArUco corners
are interpolated and refined by ``cv2.aruco.CharucoDetector.detectBoard``.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from cdpr_calib.saddle_refine import (
    SaddleRefineOptions,
    is_saddle,
    min_spacing_px,
    refine_saddles,
    saddle_radius,
    symmetry_score,
)
from cdpr_calib.targets import BoardSpec, Targets, corner_points_board, cv_board
from cdpr_core.types import FloatArray
from cdpr_perception.cameras import PerceptionCamera, cam_resolution, project_base
from cdpr_perception.observations import CameraCorners


def sub_dictionary(name: str, n: int) -> cv2.aruco.Dictionary:
    """The first ``n`` markers of OpenCV's predefined dictionary ``name`` (same ids).

    Identification cost grows with the dictionary size (DICT_5X5_1000 takes ~13x longer than
    DICT_5X5_50 on a small ROI with OpenCV 5); the platform target uses only its own ids.
    """
    full = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    if n >= full.bytesList.shape[0]:
        return full
    return cv2.aruco.Dictionary(full.bytesList[:n].copy(), full.markerSize, full.maxCorrectionBits)


#: Saddle refinement options of the detector: 4 damped Gauss-Newton iterations at most and a
#: 1e-3 px step tolerance (``refine_saddles``' defaults, 30 and 1e-5 px, take 3-4x longer; on
#: the rendered full-resolution sequence the corners move by 5e-4 px RMS, 6e-3 px at most,
#: against their 0.03 px error; 6 iterations: 1.6e-4 / 2e-3 px).
TRACKING_REFINE = SaddleRefineOptions(max_iterations=4, step_tol_px=1e-3)


def symmetry_grouped(gray: NDArray[np.uint8], uv: FloatArray, radii: NDArray[np.int64]
                     ) -> FloatArray:
    """:func:`cdpr_calib.saddle_refine.symmetry_score` (n,) of corners ``uv`` (n, 2) px, disc
    radius each (n,), computed on the image crop around them (the function converts the image
    it is given to float64: ~30 ms for a whole 12 MP image, against ~0.1 ms for the crop;
    same values, the crop reaches 2 px beyond every disc)."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    out = np.full(len(uv), np.inf)
    if len(uv) == 0:
        return out
    h, w = gray.shape[:2]
    for r in np.unique(radii):
        m = radii == r
        q = uv[m]
        x0 = int(max(np.floor(q[:, 0].min()) - r - 2, 0))
        y0 = int(max(np.floor(q[:, 1].min()) - r - 2, 0))
        x1 = int(min(np.ceil(q[:, 0].max()) + r + 3, w))
        y1 = int(min(np.ceil(q[:, 1].max()) + r + 3, h))
        out[m] = symmetry_score(gray[y0:y1, x0:x1], q - np.array([x0, y0], float), int(r))
    return out


@dataclass
class _Predicted:
    """Predicted corners of one camera between the stages of
    :meth:`PlatformTargetDetector.predicted_corners`: ``uv`` (moved by cornerSubPix, then
    refined), ``uv_pred`` the prediction, ``radius`` the disc radius and ``max_shift`` (px)
    per corner."""

    cam_index: int
    board: NDArray[np.int64]
    corner_id: NDArray[np.int64]
    uv_pred: FloatArray
    uv: FloatArray
    p_platform: FloatArray
    radius: NDArray[np.int64]
    max_shift: FloatArray


@dataclass
class PlatformTarget:
    """The platform target: boards, their corners in the platform frame and global ids.

    Attributes
    ----------
    specs : the boards.
    T_platform_board : (4, 4) per board.
    p_platform : per board, (n_b, 3) ChArUco corners in the platform frame (row = ChArUco id).
    id_offset : per board, global corner id of its ChArUco corner 0.
    """

    specs: list[BoardSpec]
    T_platform_board: list[FloatArray]
    p_platform: list[FloatArray]
    id_offset: list[int]

    @classmethod
    def from_targets(cls, targets: Targets) -> PlatformTarget:
        """From ``targets.yaml``'s ``platform`` list. Raises ValueError when it is empty."""
        if not targets.platform:
            raise ValueError("targets.yaml has no platform target ('platform' list is empty)")
        specs, Ts, pts, offs = [], [], [], []
        off = 0
        for pb in targets.platform:
            spec = targets.board(pb.board)
            T = np.asarray(pb.T_platform_board, float)
            p = corner_points_board(spec)
            specs.append(spec)
            Ts.append(T)
            pts.append(p @ T[:3, :3].T + T[:3, 3])
            offs.append(off)
            off += len(p)
        return cls(specs, Ts, pts, offs)

    def all_points(self) -> FloatArray:
        """All corners (N, 3), platform frame, in global id order."""
        return np.concatenate(self.p_platform)

    def normals_platform(self) -> FloatArray:
        """Board normals (n_boards, 3) pointing out of the printed face, platform frame.

        OpenCV's board z axis points into the board, so the visible side faces -z.
        """
        return np.array([-T[:3, 2] for T in self.T_platform_board])


@dataclass
class DetectionResult:
    """Corners found in one image and how they were found."""

    corners: CameraCorners | None
    mode: str
    message: str = ""


class PlatformTargetDetector:
    """Detect the platform target in pose-camera images (see module docstring).

    Parameters
    ----------
    target : the platform target.
    min_corners : fewer corners on a board => the board is dropped.
    roi_margin_px : margin added around the predicted target box in tracking mode.
    coarse_min_px : full searches on images at least this large first look for the markers at
        half resolution, then detect at full resolution in the box around them.
    min_marker_perimeter_rate : ArUco ``minMarkerPerimeterRate`` (smallest marker perimeter as
        a fraction of the searched image's larger side). OpenCV's 0.03 is 123 px on a 4096 px
        image: the cogiro-12 platform markers (0.26 m, 37 px at 12.3 m) seen more than ~45 deg
        off their normal by the farthest camera would be missed by full searches, hence 0.02.
    symmetric_refine : refine the ChArUco corners by point symmetry
        (:func:`cdpr_calib.saddle_refine.refine_saddles`)
        after OpenCV's ``cornerSubPix``.
    refine_options : options of that refinement (default :data:`TRACKING_REFINE`).
    """

    def __init__(self, target: PlatformTarget, min_corners: int = 4,
                 roi_margin_px: float = 40.0, coarse_min_px: int = 2500,
                 min_marker_perimeter_rate: float = 0.02,
                 symmetric_refine: bool = True,
                 refine_options: SaddleRefineOptions | None = TRACKING_REFINE) -> None:
        self.target = target
        self.symmetric_refine = symmetric_refine
        self.refine_options = refine_options
        self.coarse_min_px = coarse_min_px
        self.min_corners = min_corners
        self.roi_margin_px = roi_margin_px
        self._min_marker_perimeter_rate = float(min_marker_perimeter_rate)
        self._local = threading.local()
        self._detectors()  # this thread's, and bad board specs fail here

    def _detectors(self, fast: bool = False
                   ) -> tuple[dict[str, cv2.aruco.ArucoDetector],
                              list[cv2.aruco.CharucoDetector]]:
        """The calling thread's OpenCV ArUco and ChArUco detectors (built on first use: the
        detector objects carry state and are not shared between threads). ``fast``: ArUco
        detectors thresholding at one window size (13 px) instead of OpenCV's three (3, 13,
        23 px): ~2.5x faster on a tracking ROI, for the lock verification, which falls back to
        the full ones when they find nothing."""
        loc = self._local
        if not hasattr(loc, "aruco"):
            dparams = cv2.aruco.DetectorParameters()
            dparams.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
            dparams.minMarkerPerimeterRate = self._min_marker_perimeter_rate
            fparams = cv2.aruco.DetectorParameters()
            fparams.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
            fparams.minMarkerPerimeterRate = self._min_marker_perimeter_rate
            fparams.adaptiveThreshWinSizeMin = fparams.adaptiveThreshWinSizeMax = 13
            specs = self.target.specs
            aruco: dict[str, cv2.aruco.ArucoDetector] = {}
            aruco_fast: dict[str, cv2.aruco.ArucoDetector] = {}
            for name in {s.dictionary for s in specs}:
                top = max(s.first_marker_id + s.n_markers for s in specs
                          if s.dictionary == name)
                aruco[name] = cv2.aruco.ArucoDetector(sub_dictionary(name, top), dparams)
                aruco_fast[name] = cv2.aruco.ArucoDetector(sub_dictionary(name, top), fparams)
            cparams = cv2.aruco.CharucoParameters()
            cparams.minMarkers = 1
            loc.charuco = [cv2.aruco.CharucoDetector(cv_board(s), cparams, dparams)
                           for s in specs]
            loc.aruco, loc.aruco_fast = aruco, aruco_fast
        return (loc.aruco_fast if fast else loc.aruco), loc.charuco

    def predict_roi(self, cam: PerceptionCamera, T_base_platform: FloatArray
                    ) -> tuple[int, int, int, int] | None:
        """Box ``(x0, y0, x1, y1)`` (inclusive pixels) around the target's corners predicted at
        ``T_base_platform``, with margin; None when the target projects outside the image."""
        p = self.target.all_points()
        p_base = p @ T_base_platform[:3, :3].T + T_base_platform[:3, 3]
        uv, depth = project_base(cam, p_base)
        w, h = cam_resolution(cam)
        ok = depth > 0
        if ok.sum() < 4:
            return None
        lo = uv[ok].min(axis=0) - self.roi_margin_px
        hi = uv[ok].max(axis=0) + self.roi_margin_px
        x0, y0 = int(max(lo[0], 0)), int(max(lo[1], 0))
        x1, y1 = int(min(hi[0], w - 1)), int(min(hi[1], h - 1))
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        return x0, y0, x1, y1

    def _detect_in(self, gray: NDArray[np.uint8], cam_index: int,
                   offset: tuple[int, int], refine: bool = True,
                   fast: bool = False) -> CameraCorners | None:
        boards, ids_all, uvs, pts, radii = [], [], [], [], []
        markers: dict[str, tuple[Sequence[Any], NDArray[Any]]] = {}
        aruco, charuco = self._detectors(fast)
        for dic_name, det in aruco.items():
            corners, ids, _ = det.detectMarkers(gray)
            if ids is not None and len(ids):
                markers[dic_name] = (corners, ids.ravel())
        for b, spec in enumerate(self.target.specs):
            if spec.dictionary not in markers:
                continue
            corners, ids = markers[spec.dictionary]
            lo, hi = spec.first_marker_id, spec.first_marker_id + spec.n_markers
            sel = np.flatnonzero((ids >= lo) & (ids < hi))
            if len(sel) == 0:
                continue
            mc = tuple(corners[int(i)] for i in sel)
            mi = ids[sel].reshape(-1, 1).astype(np.int32)
            ch_c, ch_i, _, _ = charuco[b].detectBoard(gray, markerCorners=mc,
                                                            markerIds=mi)
            if ch_i is None or len(ch_i) < self.min_corners:
                continue
            cid = np.asarray(ch_i, np.int64).ravel()
            uv_b = np.asarray(ch_c, float).reshape(-1, 2)
            radii.append(np.full(len(cid), saddle_radius(min_spacing_px(uv_b), spec)))
            boards.append(np.full(len(cid), b))
            ids_all.append(cid + self.target.id_offset[b])
            uvs.append(uv_b)
            pts.append(self.target.p_platform[b][cid])
        if not boards:
            return None
        uv = np.concatenate(uvs)
        if self.symmetric_refine and refine:  # all boards at once, one call per disc radius
            uv = refine_saddles(gray, uv, np.concatenate(radii), self.refine_options)
        return CameraCorners(cam_index, np.concatenate(boards), np.concatenate(ids_all),
                             uv + np.asarray(offset, float), np.concatenate(pts))

    def _coarse_roi(self, gray: NDArray[np.uint8]) -> tuple[int, int, int, int] | None:
        """Box around the target's markers found on a half-resolution copy of a large image
        (None for images below ``coarse_min_px`` or when no marker is found there)."""
        h, w = gray.shape
        if max(h, w) < self.coarse_min_px:
            return None
        small = cv2.resize(gray, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        pts = []
        for det in self._detectors()[0].values():
            corners, ids, _ = det.detectMarkers(small)
            if ids is not None and len(ids):
                pts.append(np.concatenate([np.asarray(c).reshape(-1, 2) for c in corners]))
        if not pts:
            return None
        p = np.concatenate(pts) * 2.0
        span = float(np.max(p.max(0) - p.min(0)))
        m = self.roi_margin_px + 0.5 * span
        lo, hi = p.min(0) - m, p.max(0) + m
        return (int(max(lo[0], 0)), int(max(lo[1], 0)), int(min(hi[0], w - 1)),
                int(min(hi[1], h - 1)))

    def _predict_stage(self, gray: NDArray[np.uint8], cam: PerceptionCamera, cam_index: int,
                       T_pred: FloatArray, min_cos: float, max_shift_frac: float,
                       subpix: bool) -> _Predicted | None:
        """First stage of :meth:`predicted_corners`: the visible boards' corners predicted at
        ``T_pred`` and moved by ``cornerSubPix`` (None when no board is usable)."""
        h, w = gray.shape
        R, t = T_pred[:3, :3], T_pred[:3, 3]
        n_base = self.target.normals_platform() @ R.T
        C = np.asarray(cam.T_base_cam, float)[:3, 3]
        K = np.asarray(cam.K, float)
        f = 0.5 * (K[0, 0] + K[1, 1])
        boards, ids, uv0s, refs, pts, radii, shift_max = [], [], [], [], [], [], []
        for b, spec in enumerate(self.target.specs):
            p = self.target.p_platform[b]
            pb = p @ R.T + t
            view = C - pb.mean(axis=0)
            dist = float(np.linalg.norm(view))
            if float(n_base[b] @ view) / dist < min_cos:
                continue
            uv, depth = project_base(cam, pb)
            spacing = spec.square_m * f / dist
            ok = (depth > 0) & (uv[:, 0] > 8) & (uv[:, 1] > 8) & (uv[:, 0] < w - 9) & \
                (uv[:, 1] < h - 9)
            if ok.sum() < 1 or spacing < 5:
                continue
            idx = np.flatnonzero(ok)
            if subpix:
                win = int(np.clip(round(0.3 * spacing), 2, 6))
                ref = cv2.cornerSubPix(
                    gray, uv[ok].astype(np.float32).reshape(-1, 1, 2).copy(), (win, win),
                    (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 1e-3))
                refs.append(np.asarray(ref, np.float64).reshape(-1, 2))
            else:
                refs.append(uv[ok])
            uv0s.append(uv[ok])
            boards.append(np.full(len(idx), b))
            ids.append(idx + self.target.id_offset[b])
            pts.append(p[idx])
            radii.append(np.full(len(idx), saddle_radius(spacing, spec)))
            shift_max.append(np.full(len(idx), max_shift_frac * spacing))
        if not boards:
            return None
        return _Predicted(cam_index, np.concatenate(boards), np.concatenate(ids),
                          np.concatenate(uv0s), np.asarray(np.concatenate(refs), np.float64),
                          np.concatenate(pts), np.concatenate(radii),
                          np.concatenate(shift_max))

    @staticmethod
    def _gate_stage(gray: NDArray[np.uint8], pr: _Predicted, max_asymmetry: float
                    ) -> CameraCorners | None:
        """Last stage of :meth:`predicted_corners`: keep the refined corners near their
        prediction, at a saddle and point-symmetric."""
        ref = pr.uv
        good = np.linalg.norm(ref - pr.uv_pred, axis=1) < pr.max_shift
        good &= is_saddle(gray, ref)
        good[good] &= symmetry_grouped(gray, ref[good], pr.radius[good]) <= max_asymmetry
        if not good.any():
            return None
        return CameraCorners(pr.cam_index, pr.board[good], pr.corner_id[good], ref[good],
                             pr.p_platform[good])

    def predicted_corners(self, gray: NDArray[np.uint8], cam: PerceptionCamera, cam_index: int,
                          T_pred: FloatArray, min_cos: float = 0.3,
                          max_shift_frac: float = 0.3, max_asymmetry: float = 0.2,
                          subpix: bool = True) -> CameraCorners | None:
        """Marker-free tracking: refine the corners predicted at ``T_pred`` with
        ``cv2.cornerSubPix`` and keep those that converge to a saddle near the prediction.

        For images where the markers are too small to decode (e.g. resolution-scaled sets)
        but the chessboard saddles are still visible, and as the tracking detector (no marker
        decoding). The window is 30 % of the predicted corner spacing (2..6 px); a corner
        moving more than ``max_shift_frac`` of the spacing, or not at a saddle (Hessian
        determinant >= 0 on the smoothed image), or whose neighbourhood is not point-symmetric
        (:func:`cdpr_calib.saddle_refine.symmetry_score` above ``max_asymmetry``: on
        0.2-scale images the corners that converged onto marker bits, 0.5-1.7 px off, score
        0.24-1.06, the good ones 0.002-0.17), is dropped. ``subpix=False`` skips
        ``cornerSubPix`` (the symmetry refinement then starts at the prediction: only for
        predictions within ~1 px). All boards' corners are refined and scored together.
        """
        return self.predicted_corners_multi([(gray, cam, cam_index)], T_pred, min_cos,
                                            max_shift_frac, max_asymmetry, subpix)[0]

    def predicted_corners_multi(
        self, views: Sequence[tuple[NDArray[np.uint8], PerceptionCamera, int]],
        T_pred: FloatArray, min_cos: float = 0.3, max_shift_frac: float = 0.3,
        max_asymmetry: float = 0.2, subpix: bool = True) -> list[CameraCorners | None]:
        """:meth:`predicted_corners` of several cameras ``views`` (image, camera, camera
        index) at one predicted pose (the compiled refinement takes a disc radius per corner
        and reads each image in place)."""
        if not views:
            return []
        stage = [self._predict_stage(g, c, j, T_pred, min_cos, max_shift_frac, subpix)
                 for g, c, j in views]
        live = [k for k, pr in enumerate(stage) if pr is not None]
        if self.symmetric_refine and live:
            for k in live:
                pr = stage[k]
                assert pr is not None
                pr.uv = refine_saddles(views[k][0], pr.uv, pr.radius, self.refine_options)
        return [None if pr is None else self._gate_stage(views[k][0], pr, max_asymmetry)
                for k, pr in enumerate(stage)]

    def verify_markers(self, gray: NDArray[np.uint8], cam_index: int,
                       roi: tuple[int, int, int, int], min_total: int = 4) -> DetectionResult:
        """The ChArUco corners decoded from the markers in ``roi`` only, not symmetry-refined
        (OpenCV's, ~0.3 px: enough to check a lock): one threshold scale first
        (``_detectors(fast=True)``), OpenCV's three when that finds too few."""
        x0, y0, x1, y1 = roi
        crop = np.ascontiguousarray(gray[y0 : y1 + 1, x0 : x1 + 1])
        for fast in (True, False):
            found = self._detect_in(crop, cam_index, (x0, y0), refine=False, fast=fast)
            if found is not None and found.n >= min_total:
                return DetectionResult(found, "roi")
        return DetectionResult(None, "roi", "no markers decoded in the ROI")

    def detect(self, gray: NDArray[np.uint8], cam_index: int,
               roi: tuple[int, int, int, int] | None = None,
               min_total: int = 4) -> DetectionResult:
        """Corners of the target in one grey image; ``roi`` enables tracking mode."""
        if roi is not None:
            x0, y0, x1, y1 = roi
            found = self._detect_in(np.ascontiguousarray(gray[y0 : y1 + 1, x0 : x1 + 1]),
                                    cam_index, (x0, y0))
            if found is not None and found.n >= min_total:
                return DetectionResult(found, "roi")
        mode = "full" if roi is None else "roi->full"
        coarse = self._coarse_roi(gray)
        if coarse is not None:
            x0, y0, x1, y1 = coarse
            found = self._detect_in(np.ascontiguousarray(gray[y0 : y1 + 1, x0 : x1 + 1]),
                                    cam_index, (x0, y0))
            if found is not None and found.n >= min_total:
                return DetectionResult(found, mode + "(coarse)")
        found = self._detect_in(gray, cam_index, (0, 0))
        if found is None or found.n < min_total:
            n = 0 if found is None else found.n
            return DetectionResult(None, mode, f"target not found ({n} corners)")
        return DetectionResult(found, mode)
