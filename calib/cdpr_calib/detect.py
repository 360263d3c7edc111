"""ChArUco and AprilGrid corner detection over an image set, parallel and cached on disk.

Per image: ArUco markers are detected once per dictionary used by the targets
(``cv2.aruco.ArucoDetector``, sub-pixel marker corners), then each board's markers go to its
``cv2.aruco.CharucoDetector.detectBoard``, which interpolates the chessboard (saddle) corners
and refines them with ``cornerSubPix``; by default the corners are then refined again by point
symmetry (:func:`cdpr_calib.saddle_refine.refine_saddles`, disc radius from the corner
spacing and the board's white margin). Corners are in OpenCV's pixel convention.

AprilGrid boards (Kalibr's, :func:`cdpr_calib.targets.aprilgrid_corner_points`): their tags are
found by a second ``ArucoDetector`` (``markerBorderBits = 2``, the AprilTag dictionaries of the
grids, same candidate search), each tag's 4 corners map to the board's corner ids
(:func:`~cdpr_calib.targets.aprilgrid_corner_ids`), and are refined by ``cv2.cornerSubPix`` on
the full-resolution image with a window inside the tag corner's symmetric part (Kalibr's
black corner squares make each tag corner an X-junction: the window stays within the tag's
black border and the corner square, :func:`aprilgrid_window`). Kalibr drops a corner that
moved more than ``sqrt(1.5)`` px in the refinement; OpenCV's marker corners of such tags are
often 2-3 px off (the tag's contour runs into its corner squares) and ``cornerSubPix`` may stay
on them, so here a refined corner is kept when it is point-symmetric
(:data:`APRILGRID_MAX_ASYMMETRY`) and moved less than its window. Both tags of an id seen twice
(a stray tag) and corners whose window leaves the image are dropped. Being X-junctions, the tag
corners are then refined by point symmetry as the ChArUco saddles (``saddle_refine``; disc
radius = window + 1): on rendered 5 x 4 grids (640 x 480, tags 27-75 px, tilt 10-60 deg,
blur 0.7 px, noise 2) 0.030-0.038 px RMS, max 0.13 px, against 0.035-0.069 px RMS, max
0.69 px with ``cornerSubPix`` alone.

Cache: one JSON file per image in ``<cache_dir>``, named by the SHA-1 of the image file's bytes
and of the detector parameters plus the board definitions, so a rerun with other solver options
reuses them, and a changed image, board or parameter is detected again. The cache is data
(JSON), never code.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from cdpr_core.executor import Executor, chunks, executor_scope, worker_cache

from .atomic_io import write_text_atomic
from .observations import BoardDetection
from .saddle_refine import min_spacing_px, refine_saddles, saddle_radius, symmetry_score
from .targets import (
    CODED_TYPES,
    BoardSpec,
    Targets,
    aprilgrid_corner_ids,
    board_to_dict,
    cv_board,
)

DETECTOR_VERSION = 2
APRILGRID_VERSION = 2
"""Part of the cache key of sets with AprilGrids only (2: point-symmetry refinement)."""
APRILGRID_MAX_ASYMMETRY = 0.3
"""A refined tag corner whose :func:`~cdpr_calib.saddle_refine.symmetry_score` over the window
exceeds this is dropped: it is not on the X-junction (good corners score < 0.1 on rendered
grids, corners left on a stray seed ~1.4)."""
APRILGRID_WIN_PX = (2, 8)
"""Bounds of the ``cornerSubPix`` half window on AprilGrid corners (Kalibr: always 2)."""


@dataclass(frozen=True)
class DetectorParams:
    """Detection settings (all part of the cache key).

    Attributes
    ----------
    min_corners : int
        A board detection with fewer ChArUco corners is dropped.
    min_markers : int
        Markers adjacent to a corner needed to interpolate it (CharucoParameters.minMarkers).
    marker_refine : bool
        Sub-pixel refinement of the marker corners (CORNER_REFINE_SUBPIX).
    min_marker_perimeter_rate : float
        ArUco ``minMarkerPerimeterRate`` (OpenCV's default). 0.01 finds the far boards of a
        large site (5 -> 32 board views in 40 frames of a pose camera at half resolution) but
        costs 40 % more time and did not change the calibration on the half-resolution set
        (median 0.050 deg / 1.45 mm vs 0.047 deg / 1.67 mm).
    marker_downscale_above_px : int
        Images whose larger side exceeds this are searched for markers at half resolution
        (the marker corners only seed the ChArUco interpolation; the chessboard corners are
        refined on the full-resolution image). 0: never.
    saddle_refine : bool
        Refine the ChArUco (and AprilGrid) corners by point symmetry after ``cornerSubPix``
        (:func:`cdpr_calib.saddle_refine.refine_saddles`).
    saddle_radius_rule, saddle_radius_max_px :
        Disc radius of that refinement (:func:`saddle_radius`). ``"border"`` up to 12 px
        (the disc also covers the markers' black border) against ``"margin"`` up to 8 px:
        full-res rendered set 0.0035 -> 0.0032 deg / 0.14 -> 0.10 mm median, worst camera
        0.0064 -> 0.0049 deg; half res 0.012 -> 0.011 deg, worst 0.98 -> 0.61 mm.
    used_ids_only : bool
        Identify the markers only against the first ``n`` markers of each dictionary, ``n``
        the largest id its boards use + 1 (OpenCV's predefined dictionaries of one marker size
        are prefixes of each other; the dictionary's error correction is kept): the same
        markers of the boards, found 4-8x faster than against the 1000 markers of a
        ``DICT_*_1000`` (identification dominates the marker search on large images). Ids
        beyond ``n`` are then not reported as unknown markers.
    """

    min_corners: int = 4
    min_markers: int = 2
    marker_refine: bool = True
    marker_downscale_above_px: int = 2600
    min_marker_perimeter_rate: float = 0.03
    saddle_refine: bool = True
    saddle_radius_rule: str = "border"
    saddle_radius_max_px: int = 12
    used_ids_only: bool = True


@dataclass
class ImageDetections:
    """Detections in one image.

    Attributes
    ----------
    camera, frame_id, path :
    size : (w, h) or None when the image could not be read.
    boards : dict[str, (ids (n,), corners (n, 2))]
    unknown_marker_ids : list[int]
        Marker ids of the targets' dictionaries that belong to no board.
    error : str or None
        Why the image could not be used.
    """

    camera: str
    frame_id: int
    path: str
    size: tuple[int, int] | None
    boards: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    unknown_marker_ids: list[int] = field(default_factory=list)
    error: str | None = None
    cached: bool = False


def params_key(params: DetectorParams, targets: Targets) -> str:
    """Hash of the detector parameters and the board definitions."""
    blob = json.dumps(
        {
            "v": DETECTOR_VERSION,
            "cv": cv2.__version__,
            "params": asdict(params),
            "boards": [board_to_dict(b) for b in targets.boards],
        },
        sort_keys=True,
    )
    if any(b.type == "aprilgrid" for b in targets.boards):  # keys of ChArUco sets unchanged
        blob += json.dumps(
            {"aprilgrid": [APRILGRID_VERSION, APRILGRID_MAX_ASYMMETRY, list(APRILGRID_WIN_PX)]}
        )
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def aprilgrid_window(tag_corners_px: np.ndarray, spec: BoardSpec) -> int:
    """``cornerSubPix`` half window (px) for the corners of one AprilGrid tag.

    Around a tag corner the pattern is an X-junction only within ``min(2 border bits,
    gap)``: beyond, the tag's data bits and the next tags begin. The window (``2 w + 1`` px)
    stays within that radius less 1 px of blur, clipped to :data:`APRILGRID_WIN_PX`.

    Parameters
    ----------
    tag_corners_px : (4, 2) the tag's corners, px.
    spec : the AprilGrid.
    """
    side = float(np.min(np.linalg.norm(np.roll(tag_corners_px, -1, axis=0) - tag_corners_px,
                                       axis=1)))  # fmt: skip
    frac = min(spec.border_bits / spec.marker_bits, spec.tag_spacing)
    lo, hi = APRILGRID_WIN_PX
    return int(np.clip(np.floor(frac * side - 1.0), lo, hi))


class _BoardDetector:
    """Marker detectors per dictionary, one CharucoDetector per ChArUco board, the AprilGrids."""

    def __init__(self, boards: list[BoardSpec], params: DetectorParams) -> None:
        self.specs = [b for b in boards if b.type == "charuco"]
        self.grids = [b for b in boards if b.type == "aprilgrid"]
        self.plain = [b for b in boards if b.type not in CODED_TYPES]
        dparams = cv2.aruco.DetectorParameters()
        if params.marker_refine:
            dparams.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        dparams.minMarkerPerimeterRate = float(params.min_marker_perimeter_rate)
        self.dict_names, self.markers = _marker_detector(self.specs, dparams,
                                                         params.used_ids_only)
        # AprilGrid tags: 2-bit border (one detector for all grids); corners refined below
        gparams = cv2.aruco.DetectorParameters()
        if params.marker_refine:  # seeds within Kalibr's max shift of the refined corners
            gparams.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        gparams.minMarkerPerimeterRate = float(params.min_marker_perimeter_rate)
        gparams.markerBorderBits = self.grids[0].border_bits if self.grids else 2
        self.grid_dict_names, self.grid_markers = _marker_detector(self.grids, gparams,
                                                                   params.used_ids_only)
        self.grid_corner_ids = {b.name: aprilgrid_corner_ids(b) for b in self.grids}
        cparams = cv2.aruco.CharucoParameters()
        cparams.minMarkers = int(params.min_markers)
        self.charuco = {
            b.name: cv2.aruco.CharucoDetector(cv_board(b), cparams, dparams) for b in self.specs
        }
        self.min_corners = params.min_corners
        self.downscale_above = params.marker_downscale_above_px
        self.saddle_refine = params.saddle_refine
        self.radius_rule = params.saddle_radius_rule
        self.radius_max = params.saddle_radius_max_px

    def detect(
        self, gray: np.ndarray
    ) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], list[int]]:
        out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        unknown: set[int] = set()
        half = None
        if self.downscale_above and max(gray.shape) > self.downscale_above:
            half = cv2.resize(
                gray, (gray.shape[1] // 2, gray.shape[0] // 2), interpolation=cv2.INTER_AREA
            )
        for spec in self.plain:
            uv_plain = detect_plain_board(gray, spec)
            if uv_plain is not None:
                out[spec.name] = (np.arange(spec.n_corners, dtype=np.int64), uv_plain)
        if self.grid_markers is not None:
            corners, ids_all, dict_idx = _find_markers(self.grid_markers, gray, half)
            unknown.update(self._detect_grids(gray, corners, ids_all, dict_idx, out))
        if self.markers is None:
            return out, sorted(unknown)
        corners, ids_all, dict_idx = _find_markers(self.markers, gray, half)
        if len(ids_all) == 0:
            return out, sorted(unknown)
        for k, dic_name in enumerate(self.dict_names):
            in_dict = np.flatnonzero(dict_idx == k)
            if len(in_dict) == 0:
                continue
            ids = ids_all[in_dict]
            claimed = np.zeros(len(ids), dtype=bool)
            for spec in self.specs:
                if spec.dictionary != dic_name:
                    continue
                lo, hi = spec.first_marker_id, spec.first_marker_id + spec.n_markers
                sel = (ids >= lo) & (ids < hi)
                claimed |= sel
                if sel.sum() < 1:
                    continue
                mc = tuple(corners[int(in_dict[i])] for i in np.nonzero(sel)[0])
                mi = ids[sel].reshape(-1, 1).astype(np.int32)
                ch_c, ch_i, _, _ = self.charuco[spec.name].detectBoard(
                    gray, markerCorners=mc, markerIds=mi
                )
                if ch_i is None or len(ch_i) < self.min_corners:
                    continue
                uv = np.asarray(ch_c, dtype=float).reshape(-1, 2)
                if self.saddle_refine:
                    rad = saddle_radius(min_spacing_px(uv), spec, hi=self.radius_max,
                                        rule=self.radius_rule)
                    uv = refine_saddles(gray, uv, rad)
                out[spec.name] = (np.asarray(ch_i, dtype=np.int64).ravel(), uv)
            unknown.update(int(i) for i in ids[~claimed])
        return out, sorted(unknown)

    def _detect_grids(
        self,
        gray: np.ndarray,
        corners: tuple[np.ndarray, ...],
        ids_all: np.ndarray,
        dict_idx: np.ndarray,
        out: dict[str, tuple[np.ndarray, np.ndarray]],
    ) -> list[int]:
        """AprilGrid corners into ``out``; returns the tag ids that are on no grid."""
        unknown: list[int] = []
        h, w = gray.shape[:2]
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 1e-3)
        for k, dic_name in enumerate(self.grid_dict_names):
            in_dict = np.flatnonzero(dict_idx == k)
            ids = ids_all[in_dict]
            claimed = np.zeros(len(ids), dtype=bool)
            for spec in self.grids:
                if spec.dictionary != dic_name:
                    continue
                tag = ids - spec.first_marker_id
                sel = (tag >= 0) & (tag < spec.n_markers)
                claimed |= sel
                # an id seen twice: a stray tag, both ambiguous (Kalibr stops on these)
                vals, counts = np.unique(tag[sel], return_counts=True)
                sel &= ~np.isin(tag, vals[counts > 1])
                cid_list, uv_list, rad_list = [], [], []
                for j in np.flatnonzero(sel):
                    c0 = np.asarray(corners[int(in_dict[j])], dtype=np.float32).reshape(4, 2)
                    win = aprilgrid_window(c0.astype(float), spec)
                    keep = ((c0[:, 0] >= win + 1) & (c0[:, 0] <= w - 2 - win)
                            & (c0[:, 1] >= win + 1) & (c0[:, 1] <= h - 2 - win))  # fmt: skip
                    if not keep.any():
                        continue
                    c1 = cv2.cornerSubPix(gray, c0[keep].reshape(-1, 1, 2).copy(), (win, win),
                                          (-1, -1), crit).reshape(-1, 2)  # fmt: skip
                    ok = ((np.linalg.norm(c1 - c0[keep], axis=1) <= win)
                          & (symmetry_score(gray, c1.astype(float), win)
                             <= APRILGRID_MAX_ASYMMETRY))
                    cid_list.append(self.grid_corner_ids[spec.name][int(tag[j])][keep][ok])
                    uv_list.append(np.asarray(c1[ok], dtype=float))
                    rad_list.append(np.full(int(ok.sum()), win + 1, dtype=np.int64))
                if not cid_list:
                    continue
                cid = np.concatenate(cid_list)
                if len(cid) < self.min_corners:
                    continue
                uv = np.concatenate(uv_list)
                if self.saddle_refine:  # tag corners are X-junctions (Kalibr's corner squares)
                    uv = refine_saddles(gray, uv, np.concatenate(rad_list))
                order = np.argsort(cid)
                out[spec.name] = (cid[order].astype(np.int64), uv[order])
            unknown.extend(int(i) for i in ids[~claimed])
        return unknown


def _blob_detector(gray: np.ndarray) -> Any:
    """Blob detector of ``findCirclesGrid`` for circles of 3 px up to a third of the image
    (OpenCV's default stops at 5000 px area, a 80 px circle)."""
    p = cv2.SimpleBlobDetector.Params()
    p.minArea = 7.0
    p.maxArea = float(gray.shape[0] * gray.shape[1]) / 9.0
    return cv2.SimpleBlobDetector.create(p)


def detect_plain_board(gray: np.ndarray, spec: BoardSpec) -> np.ndarray | None:
    """Points (n, 2) px of a checkerboard (``cv2.findChessboardCornersSB``, exhaustive and
    accurate) or circle grid (``cv2.findCirclesGrid``) in the order of
    :func:`cdpr_calib.targets.plain_grid_points`; None when the whole pattern is not found
    (these boards have no markers: they are found whole or not at all)."""
    if spec.type == "checkerboard":
        ok, pts = cv2.findChessboardCornersSB(
            gray, spec.squares, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    else:
        flags = cv2.CALIB_CB_ASYMMETRIC_GRID if spec.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
        ok, pts = cv2.findCirclesGrid(gray, spec.squares, flags=flags,
                                      blobDetector=_blob_detector(gray))
    if not ok or pts is None or len(pts) != spec.n_corners:
        return None
    return np.asarray(pts, dtype=float).reshape(-1, 2)


def _marker_detector(
    specs: list[BoardSpec], dparams: cv2.aruco.DetectorParameters, used_ids_only: bool
) -> tuple[list[str], cv2.aruco.ArucoDetector | None]:
    """One ``ArucoDetector`` for the dictionaries of ``specs`` (in order), None if no specs.

    With ``used_ids_only`` each dictionary is cut to the ids its boards use (see
    :class:`DetectorParams`).
    """
    names: list[str] = []
    for b in specs:
        if b.dictionary not in names:
            names.append(b.dictionary)
    if not names:
        return names, None
    dicts = []
    for name in names:
        dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        if used_ids_only:
            n = max(b.first_marker_id + b.n_markers for b in specs if b.dictionary == name)
            dic = cv2.aruco.Dictionary(dic.bytesList[:n].copy(), dic.markerSize,
                                       dic.maxCorrectionBits)
        dicts.append(dic)
    # one candidate search for all dictionaries, each candidate identified in each
    det = cv2.aruco.ArucoDetector(dicts[0], dparams)
    det.setDictionaries(dicts)
    return names, det


def _find_markers(
    det: cv2.aruco.ArucoDetector, gray: np.ndarray, half: np.ndarray | None
) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
    """Marker corners (full-resolution px), ids (n,) and dictionary indices (n,).

    Searched in ``half`` (the image at half resolution) when given.
    """
    if half is not None:
        corners, ids_all, _, dict_idx = det.detectMarkersMultiDict(half)
        # centre of half-resolution pixel i is full-resolution coordinate 2 i + 0.5
        corners = tuple(np.asarray(c, dtype=np.float32) * 2.0 + 0.5 for c in corners)
    else:
        corners, ids_all, _, dict_idx = det.detectMarkersMultiDict(gray)
    if ids_all is None or len(ids_all) == 0:
        return (), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return tuple(corners), np.asarray(ids_all).ravel(), np.asarray(dict_idx).ravel()


_WORKER: dict[str, Any] = {}


def _init_worker(boards: list[dict[str, Any]], params: dict[str, Any]) -> _BoardDetector:
    from .targets import targets_from_dict

    t = targets_from_dict({"boards": boards, "platform": [], "fixed": []})
    _WORKER["det"] = _BoardDetector(t.boards, DetectorParams(**params))
    return _WORKER["det"]


def _to_json(d: ImageDetections) -> dict[str, Any]:
    return {
        "size": list(d.size) if d.size else None,
        "boards": {
            k: {"ids": v[0].tolist(), "corners": v[1].tolist()} for k, v in d.boards.items()
        },
        "unknown_marker_ids": d.unknown_marker_ids,
        "error": d.error,
    }


def _from_json(data: dict[str, Any], camera: str, frame_id: int, path: str) -> ImageDetections:
    boards = {
        k: (
            np.asarray(v["ids"], dtype=np.int64),
            np.asarray(v["corners"], dtype=float).reshape(-1, 2),
        )
        for k, v in data.get("boards", {}).items()
    }
    size = tuple(data["size"]) if data.get("size") else None
    return ImageDetections(
        camera,
        frame_id,
        path,
        size,  # type: ignore[arg-type]
        boards,
        [int(i) for i in data.get("unknown_marker_ids", [])],
        data.get("error"),
        cached=True,
    )


DETECT_CHUNK = 8
"""Images per detection task."""


def _detect_chunk(shared: tuple[list[dict[str, Any]], dict[str, Any], str],
                  tasks: list[tuple[str, int, str, str | None, str]]
                  ) -> list[ImageDetections]:  # fmt: skip
    """Detect a chunk of images with this worker's detector (built once per job)."""
    boards, params, pkey = shared
    _WORKER["det"] = worker_cache("cdpr_calib.detector", pkey,
                                  lambda: _init_worker(boards, params))  # fmt: skip
    return [_detect_one(t) for t in tasks]


def _detect_one(task: tuple[str, int, str, str | None, str]) -> ImageDetections:
    camera, frame_id, path, cache_dir, pkey = task
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        return ImageDetections(camera, frame_id, path, None, error=f"cannot read: {exc}")
    digest = hashlib.sha1(raw).hexdigest()
    cache_file = Path(cache_dir) / f"{digest}_{pkey}.json" if cache_dir else None
    if cache_file is not None and cache_file.is_file():
        try:
            return _from_json(json.loads(cache_file.read_text()), camera, frame_id, path)
        except (OSError, ValueError, KeyError, TypeError):
            pass  # a damaged cache entry is recomputed
    gray = cv2.imdecode(np.frombuffer(raw, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        res = ImageDetections(camera, frame_id, path, None, error="cannot decode the image")
    else:
        boards, unknown = _WORKER["det"].detect(gray)
        res = ImageDetections(
            camera, frame_id, path, (int(gray.shape[1]), int(gray.shape[0])), boards, unknown
        )
    if cache_file is not None:
        try:
            write_text_atomic(cache_file, json.dumps(_to_json(res)), durable=False)
        except OSError:
            pass  # caching is an optimisation only
    return res


def detect_images(
    images: Iterable[tuple[str, int, Path]],
    targets: Targets,
    params: DetectorParams | None = None,
    cache_dir: Path | None = None,
    jobs: int = 1,
    progress: Callable[[int], None] | None = None,
    executor: Executor | None = None,
) -> list[ImageDetections]:
    """Detect every target board in every image.

    Parameters
    ----------
    images : iterable of (camera, frame_id, path)
    targets : Targets
        Board definitions (only ``boards`` are used here).
    params : DetectorParams, optional
    cache_dir : Path, optional
        Folder of the detection cache (created if needed); None: no cache.
    jobs : int
        Worker processes (1: in this process) when no ``executor`` is given or installed.
    progress : callable, optional
        Called with the number of images after every chunk of images.
    executor : Executor, optional
        Where the detection tasks run (:mod:`cdpr_core.executor`; default: the one installed
        by ``default_executor``, else ``jobs`` local processes).

    Returns
    -------
    list[ImageDetections], in the order of ``images``.
    """
    p = params or DetectorParams()
    tasks_in = list(images)
    pkey = params_key(p, targets)
    cdir = None
    if cache_dir is not None:
        Path(cache_dir).mkdir(parents=True, exist_ok=True)
        cdir = str(cache_dir)
    tasks = [(c, int(f), str(path), cdir, pkey) for c, f, path in tasks_in]
    shared = ([board_to_dict(b) for b in targets.boards], asdict(p), pkey)
    out: list[ImageDetections] = []
    with executor_scope(jobs, executor) as ex:
        for res in ex.map(_detect_chunk, chunks(tasks, DETECT_CHUNK), shared=shared):
            if not res.ok:  # a bug, not a bad image (those are recorded per image)
                raise RuntimeError(f"detection failed: {res.error}\n{res.traceback or ''}")
            out.extend(res.value)
            if progress:
                progress(len(res.value))
    return out


def to_board_detections(dets: list[ImageDetections]) -> list[BoardDetection]:
    """Flatten image detections to the solver's :class:`BoardDetection` list."""
    out = []
    for d in dets:
        for name, (ids, corners) in d.boards.items():
            out.append(BoardDetection(d.camera, d.frame_id, name, ids, corners))
    return out
