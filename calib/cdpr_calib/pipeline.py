"""The on-site calibration pipeline: image set -> detections -> initialisation -> bundle
adjustment -> ``rig.yaml`` (+ report).

Stages (each with a progress bar on stderr when ``progress`` is on):

1. detection of every board of ``targets.yaml`` in every image (parallel, cached),
2. per-camera intrinsics (``cv2.calibrateCamera``, or an initial guess file),
3. extrinsics from the camera graph (PnP + chaining from the fixed surveyed boards, or from
   a reference camera in relative mode: :mod:`cdpr_calib.gauge`),
4. one bundle adjustment of board/platform poses, extrinsics and intrinsics with robust
   reweighting and outlier rejection; covariances from the final problem,
5. trust checks, then ``rig.yaml`` written atomically (an existing file is replaced only then).

The set's own ``rig.yaml`` (ground truth of synthetic sets) is never read.
"""

from __future__ import annotations

import datetime
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_core.geometry import cov_base_from_body
from cdpr_core.progress import progress_bar

from .ba_information import camera_ties, tie_corners, tie_text
from .ba_motion import BoardScaleModel, MotionModel
from .ba_problem import (
    BAOptions,
    BAProblem,
    BAResult,
    BundleAdjustmentError,
    bundle_adjust,
)
from .camera_graph import (
    CameraGraphError,
    bodies_from_cameras,
    build_groups,
    pnp_edges,
)
from .camera_model import CameraModel
from .detect import DetectorParams, ImageDetections, detect_images, to_board_detections
from .gauge import Gauge, GaugeError, relative_layout, setup_gauge
from .intrinsics_init import (
    IntrinsicsInitError,
    IntrinsicsInitOptions,
    LowCoverageError,
    calibrate_intrinsics,
)
from .lens import lens_model
from .motion_calib import (
    MotionOptions,
    motion_lines,
    motion_models,
    motion_summary,
    motion_warnings,
)
from .observations import (
    BoardDetection,
    FloatArray,
    TargetLayout,
    merge_static_detections,
    merge_still_platform,
)
from .projection import intrinsics_to_K_dist
from .rig_covariance import RigCovariance
from .rig_io import Rig, RigFileError, load_rig, save_rig
from .targets import TargetFileError, Targets, corner_points_board, load_targets

TOOL_VERSION = "cdpr-calib 0.1"


class CalibrationError(RuntimeError):
    """The calibration cannot be done or is not trustworthy; the message says why."""


class UntrustworthyCalibrationError(CalibrationError):
    """The calibration ran but fails its trust checks (:class:`TrustLimits`); nothing written."""


@dataclass
class TrustLimits:
    """Limits beyond which a calibration is reported as not trustworthy.

    Attributes
    ----------
    max_rms_px : float
        Per-camera RMS reprojection error of the inliers.
    max_rot_sigma_deg, max_trans_sigma_mm : float
        Per-camera extrinsic 1-sigma (largest axis).
    min_frames : int
        Frames in which a camera saw a board.
    max_rejected_fraction : float
    """

    max_rms_px: float = 2.0
    max_rot_sigma_deg: float = 0.5
    max_trans_sigma_mm: float = 50.0
    min_frames: int = 3
    max_rejected_fraction: float = 0.2


@dataclass
class InitialGuess:
    """Initial (or fixed) camera parameters from ``--init``."""

    intrinsics: dict[str, FloatArray] = field(default_factory=dict)
    resolution: dict[str, tuple[int, int]] = field(default_factory=dict)
    T_base_cam: dict[str, FloatArray] = field(default_factory=dict)
    roles: dict[str, tuple[str, dict[str, Any] | None]] = field(default_factory=dict)
    lens: dict[str, str] = field(default_factory=dict)
    """Lens model per camera (``rig.yaml`` name); radtan (``opencv``) where absent."""
    topics: dict[str, str] = field(default_factory=dict)
    """Image topic per camera where the initial guess names one (a camchain's ``rostopic``)."""


@dataclass
class CalibrationOutput:
    """Everything a report or a benchmark needs."""

    cameras: list[str]
    resolution: dict[str, tuple[int, int]]
    detections: list[ImageDetections]
    board_detections: list[BoardDetection]
    layout: TargetLayout
    result: BAResult
    rig: Rig
    summary: dict[str, Any]
    warnings: list[str]
    timings_s: dict[str, float]
    robot_A_base: FloatArray | None = None


def load_initial_guess(path: str | Path) -> InitialGuess:
    """Read ``--init``: a Kalibr ``camchain.yaml`` or a ``rig.yaml`` (nominal or earlier
    calibration). Raises :class:`CalibrationError` naming the file."""
    import yaml

    from .export import CamchainError, read_camchain

    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise CalibrationError(f"cannot read initial guess {p}: {exc}") from None
    guess = InitialGuess()
    if isinstance(data, dict) and "cameras" in data:
        try:
            rig = load_rig(p)
        except RigFileError as exc:
            raise CalibrationError(str(exc)) from None
        for c in rig.cameras:
            guess.intrinsics[c.name] = c.intrinsics
            guess.lens[c.name] = c.model
            guess.resolution[c.name] = c.resolution
            guess.T_base_cam[c.name] = c.T_base_cam.copy()
            guess.roles[c.name] = (c.role, c.pair)
        return guess
    try:
        chain = read_camchain(p)
    except CamchainError as exc:
        raise CalibrationError(str(exc)) from None
    for cc in chain:
        guess.intrinsics[cc.name] = lens_model(cc.model).pack(cc.K, cc.dist)
        guess.lens[cc.name] = cc.model
        guess.resolution[cc.name] = cc.resolution
        if cc.T_base_cam is not None:
            guess.T_base_cam[cc.name] = cc.T_base_cam
        if cc.role is not None:
            guess.roles[cc.name] = (cc.role, cc.pair)
        if cc.rostopic is not None:
            guess.topics[cc.name] = cc.rostopic
    return guess


def layout_from_targets(targets: Targets) -> TargetLayout:
    """The solver's view of ``targets.yaml``."""
    return TargetLayout(
        board_points={b.name: corner_points_board(b) for b in targets.boards},
        fixed={f.board: f.T_base_board for f in targets.fixed},
        platform={p.board: p.T_platform_board for p in targets.platform},
        survey_sigma={f.board: 1e-3 * f.survey_sigma_mm for f in targets.fixed
                      if f.survey_sigma_mm is not None},
        survey_corners={f.board: np.asarray(f.survey_corners, dtype=np.int64)
                        for f in targets.fixed if f.survey_corners is not None},
    )


def _open_set(set_dir: Path, recording: Any = None, scratch: Path | None = None) -> Any:
    """Any recording (:func:`cdpr_calib.recordings.open_recording`; ``recording``: its
    :class:`~cdpr_calib.recordings.RecordingOptions`)."""
    from cdpr_calib.image_set import DatasetError
    from cdpr_calib.recordings import RecordingOptions, open_recording

    opts = recording or RecordingOptions()
    try:
        return open_recording(set_dir, fmt=opts.fmt, topics=opts.topics, sync=opts.sync,
                              scratch=scratch, check_files=False)
    except DatasetError as exc:
        raise CalibrationError(str(exc)) from None


def _load_survey(path: str | Path) -> Any:
    from .survey import SurveyFileError, load_survey

    try:
        return load_survey(path)
    except SurveyFileError as exc:
        raise CalibrationError(str(exc)) from None


def _survey_points_stage(gauge: Any, survey: Any, reader: Any, cameras: list[str],
                         intr: dict[str, FloatArray], guess: InitialGuess,
                         progress: bool = False) -> Any:
    """The survey markers found in the recording and the gauge they hold
    (:func:`cdpr_calib.survey_markers.survey_stage`)."""
    from .survey_markers import survey_stage

    if hasattr(reader, "detections"):
        raise CalibrationError(f"--survey needs the images (the survey markers are detected in "
                               f"them); {getattr(reader, 'root', 'the recording')} holds "
                               "detections only")
    try:
        return survey_stage(gauge, survey, reader, cameras, intr,
                            lambda c: lens_model(guess.lens.get(c, "opencv")), progress)
    except GaugeError as exc:
        raise CalibrationError(f"--survey {survey.source}: {exc}") from None


def survey_points_summary(res: BAResult, observations: list[Any]) -> dict[str, dict[str, Any]]:
    """Per surveyed point: its position estimated in the BA [m] and its 1-sigma per axis [mm]
    (the survey's and the images' together), the cameras whose views of it were used and
    the RMS of their residuals [px]."""
    out: dict[str, dict[str, Any]] = {}
    for p, x in res.points.items():
        used = [(o.camera, r) for o, r, m in zip(observations, res.point_residuals,
                                                 res.point_inliers, strict=True)
                if m and o.point == p]  # fmt: skip
        cov = res.cov_points.get(p, np.zeros((3, 3)))
        out[p] = {"xyz_m": [float(v) for v in x],
                  "sigma_mm": [float(1e3 * np.sqrt(max(d, 0.0))) for d in np.diag(cov)],
                  "cameras": [c for c, _ in used],
                  "rms_px": float(np.sqrt(np.mean([r @ r for _, r in used]))) if used
                  else float("nan")}
    return out


def camera_topics(reader: Any) -> dict[str, str]:
    """Camera -> bag topic of a recording read from a bag (empty for other formats)."""
    streams = getattr(reader, "streams", None) or {}
    return {c: s.topic for c, s in streams.items() if getattr(s, "topic", None)}


def match_init_cameras(guess: InitialGuess, cameras: list[str],
                       topics: dict[str, str]) -> InitialGuess:
    """``guess`` with its cameras renamed to the recording's: an initial-guess camera whose
    image topic (a camchain's ``rostopic``) is the topic of a recording camera (``topics``:
    camera -> topic, :func:`camera_topics`) takes that camera's name; the others keep theirs
    (matched by name, :func:`check_init_names` judges what is left)."""
    by_topic = {t: c for c, t in topics.items() if c in cameras}
    rename = {n: by_topic[t] for n, t in guess.topics.items() if t in by_topic}
    if not rename or all(a == b for a, b in rename.items()):
        return guess
    targets = list(rename.values())
    if len(set(targets)) < len(targets):
        dup = sorted({c for c in targets if targets.count(c) > 1})
        raise CalibrationError(f"--init: several cameras have the topic of {dup}")

    def ren(d: dict[str, Any]) -> dict[str, Any]:
        kept = {k: v for k, v in d.items() if k not in rename and k not in targets}
        return {**kept, **{rename[k]: v for k, v in d.items() if k in rename}}

    return InitialGuess(ren(guess.intrinsics), ren(guess.resolution), ren(guess.T_base_cam),
                        ren(guess.roles), ren(guess.lens), ren(guess.topics))  # fmt: skip


def check_init_names(init: str | Path, guess: InitialGuess, cameras: list[str],
                     topics: dict[str, str] | None = None) -> None:
    """An ``--init`` whose cameras are not those of the recording is an error listing both
    (with their topics where known: ``topics`` camera -> recording topic, ``guess.topics``)."""
    names = set(guess.intrinsics) | set(guess.T_base_cam)
    if names == set(cameras):
        return
    only_init = sorted(names - set(cameras))
    only_rec = sorted(set(cameras) - names)

    def label(c: str, t: dict[str, str]) -> str:
        return f"{c} ({t[c]})" if c in t else c

    rec_t = topics or {}
    raise CalibrationError(
        f"--init {init} does not match the recording: its cameras are "
        f"{[label(c, guess.topics) for c in sorted(names)]}, the recording's are "
        f"{[label(c, rec_t) for c in cameras]} (only in --init: "
        f"{[label(c, guess.topics) for c in only_init] or 'none'}; only in the recording: "
        f"{[label(c, rec_t) for c in only_rec] or 'none'}); cameras are matched by topic "
        "(a camchain's rostopic), then by name: rename the cameras of one side (bags: "
        "--topics name=/topic)")


def _infer_roles(reader: Any, cameras: list[str], guess: InitialGuess, res: BAResult,
                 resolution: dict[str, tuple[int, int]], board_dets: list[BoardDetection],
                 layout: TargetLayout) -> str | None:
    """When no camera has a role and the recording has a ``robot.yaml``: the roles inferred
    from what each calibrated camera sees (:mod:`cdpr_calib.roles`), set in ``guess``; returns
    the warning that lists them (None when nothing was inferred)."""
    from .roles import RobotGeometryError, cable_starts, infer_roles

    if any(c in guess.roles for c in cameras) or not reader.has("robot.yaml"):
        return None
    try:
        A, d = cable_starts(Path(reader.root) / "robot.yaml")
    except RobotGeometryError:
        return None
    saw = {b.camera for b in board_dets if b.board in layout.platform}
    roles, reasons = infer_roles(cameras, res.T_base_cam, res.intrinsics, resolution, A, d, saw)
    guess.roles.update(roles)
    return ("no --roles: camera roles inferred from what each camera sees (check them, or give "
            "--roles rig.yaml): " + "; ".join(reasons))


def _role_warning(cameras: list[str], guess: InitialGuess, board_dets: list[BoardDetection],
                  layout: TargetLayout) -> str | None:
    """The explicit warning for cameras whose role nobody gave (they become pose cameras)."""
    unset = [c for c in cameras if c not in guess.roles]
    if not unset:
        return None
    saw_platform = {d.camera for d in board_dets if d.board in layout.platform}
    blind = [c for c in unset if c not in saw_platform]
    msg = (f"no role given for camera(s) {', '.join(unset)} (--roles, or roles in --init): "
           "they are written as 'pose' cameras, and no cable tangent will be measured with "
           "them")
    if layout.platform and blind:
        msg += (f"; {', '.join(blind)} never saw the platform target in this recording: if "
                "they are cable stereo cameras, give --roles rig.yaml naming their pairs")
    return msg


def _camera_resolutions(
    dets: list[ImageDetections], guess: InitialGuess, warnings: list[str]
) -> dict[str, tuple[int, int]]:
    sizes: dict[str, Counter[tuple[int, int]]] = defaultdict(Counter)
    for d in dets:
        if d.size is not None:
            sizes[d.camera][d.size] += 1
    res: dict[str, tuple[int, int]] = {}
    for cam, cnt in sizes.items():
        if cam in guess.resolution:
            res[cam] = tuple(guess.resolution[cam])  # type: ignore[assignment]
        else:
            res[cam] = cnt.most_common(1)[0][0]
    for d in dets:
        if d.size is not None and d.camera in res and d.size != res[d.camera]:
            warnings.append(
                f"{d.path}: image is {d.size[0]}x{d.size[1]} px, camera {d.camera} is "
                f"{res[d.camera][0]}x{res[d.camera][1]}: image skipped"
            )
            d.boards = {}
            d.error = "wrong image size"
    return res


def _smallest_marker_hint(resolution: dict[str, tuple[int, int]], params: DetectorParams) -> str:
    """What marker size the detector needs, per image size of ``resolution`` (camera ->
    (w, h) px): ArUco skips candidates whose perimeter is below ``min_marker_perimeter_rate``
    times the image's larger side."""
    if not resolution:
        return "no image could be read"
    parts = []
    for w, h in sorted(set(resolution.values())):
        side = params.min_marker_perimeter_rate * max(w, h) / 4.0
        parts.append(f"in {w}x{h} px images a marker under {side:.0f} px across is not found")
    return "; ".join(parts) + " (DetectorParams.min_marker_perimeter_rate " \
        f"{params.min_marker_perimeter_rate:g}), and its bits need ~2 px each to be decoded"


def camera_sigmas(res: BAResult, cam: str) -> tuple[float, float]:
    """Largest 1-sigma of a camera's extrinsics: rotation [deg], translation [mm]."""
    C = cov_base_from_body(res.T_base_cam[cam], res.cov_T_base_cam[cam])
    rot = float(np.degrees(np.sqrt(np.max(np.linalg.eigvalsh(C[:3, :3])))))
    tr = float(1e3 * np.sqrt(np.max(np.linalg.eigvalsh(C[3:, 3:]))))
    return rot, tr


def _load_targets(targets_path: str | Path) -> Targets:
    """``targets.yaml``, its errors as :class:`CalibrationError`."""
    try:
        return load_targets(targets_path)
    except TargetFileError as exc:
        raise CalibrationError(str(exc)) from None


def _initial_guess(init: str | Path | None, roles_from: str | Path | None,
                   cameras: list[str], topics: dict[str, str] | None = None) -> InitialGuess:
    """The initial guess of ``--init`` (checked against the recording's ``cameras``) with the
    roles and lens models of ``roles_from``.

    Parameters
    ----------
    init : path or None
        Kalibr camchain or rig.yaml (:func:`load_initial_guess`).
    roles_from : path or None
        A rig.yaml whose camera roles, stereo pairs and (where ``init`` gives none) lens
        models are copied.
    cameras : list of str
        The recording's camera names.
    topics : dict, optional
        Camera -> image topic of a recording read from a bag (:func:`camera_topics`):
        ``init``'s cameras are matched by topic first (a camchain's ``rostopic``), then by
        name (:func:`match_init_cameras`).

    Returns
    -------
    InitialGuess
        Empty without ``init`` and ``roles_from``.
    """
    guess = load_initial_guess(init) if init is not None else InitialGuess()
    if init is not None:
        guess = match_init_cameras(guess, cameras, topics or {})
        check_init_names(init, guess, cameras, topics)
    if roles_from is not None:
        try:
            for cam in load_rig(roles_from).cameras:
                guess.roles[cam.name] = (cam.role, cam.pair)
                guess.lens.setdefault(cam.name, cam.model)
        except RigFileError as exc:
            raise CalibrationError(str(exc)) from None
    return guess


def _robot_drawing_points(reader: Any) -> FloatArray | None:
    """The drawing points (n, 3) m, base frame, of the recording's ``robot.yaml``, or None
    (no file, or one that cannot be read: the robot only decorates the report)."""
    robot_A_base = None
    if reader.has("robot.yaml"):
        try:
            robot_A_base = reader.drawing_points()
        except Exception:  # noqa: BLE001 - the robot only decorates the report
            robot_A_base = None
    return robot_A_base


def _detect(reader: Any, cameras: list[str], targets: Targets, set_dir: Path,
            detector: DetectorParams | None, cache_dir: str | Path | None, jobs: int,
            progress: bool) -> tuple[list[tuple[str, Any, Any]], list[ImageDetections]]:
    """Stage 1: every board of ``targets`` in every image of the recording.

    Parameters
    ----------
    reader : recording
        :func:`_open_set`; precomputed detections files are read, not detected again.
    cameras : list of str
        The cameras whose images are detected.
    detector, cache_dir, jobs, progress
        As in :func:`run_calibration`.

    Returns
    -------
    images : list of (camera, frame id, path)
    dets : list of ImageDetections
        One per image.
    """
    images = [(c, f, reader.entry(c, f).path) for c in cameras for f in reader.camera_frames(c)]
    if not images:
        raise CalibrationError(f"{set_dir}: the set lists no image")
    if hasattr(reader, "detections"):  # precomputed detections files
        try:
            dets = reader.detections(targets)
        except ValueError as exc:
            raise CalibrationError(str(exc)) from None
    else:
        bar = progress_bar(total=len(images), desc="detect", enabled=progress)
        dets = detect_images(
            images,
            targets,
            detector,
            Path(cache_dir) if cache_dir else None,
            jobs,
            progress=bar.update,
        )
        bar.close()
    return images, dets


def _board_views(reader: Any, dets: list[ImageDetections], images: list[Any],
                 cameras: list[str], guess: InitialGuess, targets_path: str | Path,
                 set_dir: Path, detector: DetectorParams | None, warnings: list[str],
                 say: Callable[[str], None]
                 ) -> tuple[dict[str, tuple[int, int]], list[BoardDetection]]:
    """Stage 1 (checks): the cameras' image sizes and the board views of the detections.

    Images that failed or have another size than their camera's are skipped with a warning
    (appended to ``warnings``), as are markers of no board; no board at all, or a camera that
    saw none, is a :class:`CalibrationError` saying what marker size the detector needs.

    Returns
    -------
    resolution : dict
        Camera -> (w, h) px.
    board_dets : list of BoardDetection
    """
    origin = getattr(reader, "origin", None)
    for d in dets:
        if d.error is not None:
            where = origin(d.camera, d.frame_id) if origin else d.path
            warnings.append(f"camera {d.camera} frame {d.frame_id} {where}: {d.error}: "
                            "image skipped")
    resolution = _camera_resolutions(dets, guess, warnings)
    unknown = sorted({i for d in dets for i in d.unknown_marker_ids})
    board_dets = to_board_detections(dets)
    if unknown:
        warnings.append(
            f"markers with ids {unknown[:10]}{'...' if len(unknown) > 10 else ''} of the targets' "
            f"dictionaries belong to no board of {targets_path}"
        )
    if not board_dets:
        hint = f" (markers seen with ids not on any board: {unknown[:10]})" if unknown else ""
        raise CalibrationError(
            f"no board of {targets_path} was detected in any image of {set_dir}: check the "
            f"targets file (dictionary, squares, first_marker_id, legacy){hint}, and that "
            f"the markers are large enough in the images: "
            f"{_smallest_marker_hint(resolution, detector or DetectorParams())}"
        )
    n_det = Counter(d.camera for d in board_dets)
    say(
        f"detected {len(board_dets)} board views, {sum(len(d.corner_ids) for d in board_dets)} "
        f"corners in {len(images)} images"
    )
    missing = [c for c in cameras if n_det[c] == 0]
    if missing:
        sizes = {c: resolution[c] for c in missing if c in resolution}
        raise CalibrationError(
            f"no board detected in any image of {', '.join(missing)}: these cameras cannot be "
            "calibrated (the camera graph does not reach them); "
            f"{_smallest_marker_hint(sizes, detector or DetectorParams())}"
        )
    return resolution, board_dets


def _solver_inputs(targets: Targets, relative: bool, board_dets: list[BoardDetection],
                   merge_static: bool) -> tuple[TargetLayout, list[BoardDetection]]:
    """The solver's layout (:func:`layout_from_targets`; without the surveys in relative
    mode) and the board views, merged where the boards did not move (``merge_static``,
    :func:`run_calibration`)."""
    layout = layout_from_targets(targets)
    if relative:
        layout = relative_layout(layout)
    if merge_static:
        board_dets = merge_still_platform(merge_static_detections(board_dets, layout), layout)
    return layout, board_dets


def _init_intrinsics(cameras: list[str], guess: InitialGuess, board_dets: list[BoardDetection],
                     layout: TargetLayout, resolution: dict[str, tuple[int, int]],
                     intrinsics_options: IntrinsicsInitOptions | None, warnings: list[str]
                     ) -> tuple[dict[str, FloatArray], dict[str, str]]:
    """Stage 2: each camera's intrinsics, from the initial guess or ``cv2.calibrateCamera``
    on its own board views (:func:`cdpr_calib.intrinsics_init.calibrate_intrinsics`).

    A camera whose corners cover too little of its image is initialised with a reduced lens
    model and flagged weak (a warning in ``warnings``); any other failure is a
    :class:`CalibrationError` listing every failed camera.

    Returns
    -------
    intr : dict
        Camera -> packed intrinsics of its lens model (:mod:`cdpr_calib.lens`).
    weak : dict
        Camera -> why its intrinsics are weakly observed.
    """
    intr: dict[str, FloatArray] = {}
    failures = []
    weak: dict[str, str] = {}
    for c in cameras:
        if c in guess.intrinsics:
            intr[c] = guess.intrinsics[c].copy()
            continue
        views_c = [d for d in board_dets if d.camera == c]
        lens_c = lens_model(guess.lens.get(c, "opencv"))
        try:
            intr[c], _ = calibrate_intrinsics(c, views_c, layout, resolution[c],
                                              intrinsics_options, lens=lens_c)
        except LowCoverageError as exc:
            # a heuristic of the initialisation does not veto the calibration: a reduced
            # lens model to start, then the BA estimates all with the other cameras' help
            try:
                intr[c], _ = calibrate_intrinsics(c, views_c, layout, resolution[c],
                                                  intrinsics_options, reduced=True,
                                                  lens=lens_c)
            except IntrinsicsInitError as exc2:
                failures.append(str(exc2))
                continue
            weak[c] = str(exc)
            warnings.append(f"{exc}: initialised with a reduced lens model (k1, k2) and "
                            "estimated in the bundle adjustment with the other cameras; weakly "
                            "observed intrinsics, see their 1-sigma in the report")
        except IntrinsicsInitError as exc:
            failures.append(str(exc))
    if failures:
        raise CalibrationError("; ".join(failures))
    return intr, weak


def _init_extrinsics(cameras: list[str], board_dets: list[BoardDetection],
                     layout: TargetLayout, intr: dict[str, FloatArray], guess: InitialGuess,
                     reference_camera: str | None, relative: bool
                     ) -> tuple[list[Any], Gauge]:
    """Stage 3: initial extrinsics and board/platform poses from the camera graph (PnP of
    every board view, chained from the fixed surveyed boards, or from the reference camera in
    relative mode: :func:`cdpr_calib.gauge.setup_gauge`).

    The extrinsics of ``guess`` are used when it gives every camera's.

    Returns
    -------
    groups : list
        The board views grouped by body and frame (:func:`cdpr_calib.camera_graph.build_groups`).
    gauge : Gauge
        Frame, initial ``T_base_cam`` and body poses, and the priors that fix the gauge.
    """
    groups = build_groups(board_dets, layout)
    edges = pnp_edges(groups, intr)
    T_init = guess.T_base_cam if guess.T_base_cam and all(c in guess.T_base_cam
                                                          for c in cameras) else None
    try:
        gauge = setup_gauge(cameras, edges, layout, reference=reference_camera,
                            relative=relative, T_init=T_init)
    except (CameraGraphError, GaugeError) as exc:
        raise CalibrationError(str(exc)) from None
    return groups, gauge


def _note_gauge(gauge: Gauge, reference_camera: str | None, targets_path: str | Path,
                warnings: list[str], say: Callable[[str], None]) -> None:
    """Stage 3 (gauge): say which frame the cameras are in; in relative mode, warn that it is
    not the robot's base frame."""
    if gauge.mode == "relative":
        why = "--reference-camera" if reference_camera is not None else \
            f"{targets_path} has no fixed surveyed board"
        warnings.append(f"relative mode ({why}): the cameras are in the frame of camera "
                        f"{gauge.reference_camera}, not in the robot's base frame")
    say(f"frame: {gauge.frame}")


def _override_initial(initial_override: dict[str, Any] | None, intr: dict[str, FloatArray],
                      gauge: Gauge, groups: list[Any]
                      ) -> tuple[dict[str, FloatArray], dict[str, FloatArray], dict[Any, Any]]:
    """The initial intrinsics, ``T_base_cam`` and body poses, replaced by those of
    ``initial_override`` (benchmarks, :func:`run_calibration`); body poses it does not give
    are computed from its cameras by PnP."""
    T_base_cam, body_poses = gauge.T_base_cam, gauge.body_poses
    if initial_override:
        intr = {
            c: np.asarray(v, float).copy()
            for c, v in initial_override.get("intrinsics", intr).items()
        }
        T_base_cam = {
            c: np.asarray(v, float).copy()
            for c, v in initial_override.get("T_base_cam", T_base_cam).items()
        }
        if "body_poses" in initial_override:
            body_poses = dict(initial_override["body_poses"])
        else:
            body_poses = bodies_from_cameras(T_base_cam, pnp_edges(groups, intr))
    return intr, T_base_cam, body_poses


def _connected_views(groups: list[Any], body_poses: dict[Any, Any],
                     warnings: list[str]) -> list[Any]:
    """The board view groups the bundle adjustment uses: those of the base or of a body with
    an initial pose (the others: PnP failed, or not connected to the base; counted in a
    warning)."""
    used = [g for g in groups if g.body[0] == "base" or g.body in body_poses]
    if len(used) < len(groups):
        warnings.append(
            f"{len(groups) - len(used)} board views not connected to the base frame were left out"
        )
    return used


def _bundle_adjust(cameras: list[str], intr: dict[str, FloatArray],
                   T_base_cam: dict[str, FloatArray], body_poses: dict[Any, Any],
                   used: list[Any], fix_intrinsics: bool, guess: InitialGuess, gauge: Gauge,
                   ba_options: BAOptions | None, say: Callable[[str], None],
                   points: Any = None,
                   motion: tuple[MotionModel | None, BoardScaleModel | None] = (None, None),
                   ) -> BAResult:  # fmt: skip
    """Stage 4: one bundle adjustment of board/platform poses, extrinsics and intrinsics
    (:func:`cdpr_calib.ba_problem.bundle_adjust`: robust reweighting, outlier rejection,
    covariances of the final problem), with the gauge's priors and, where given, the surveyed
    points (``points``: the survey stage's result, :func:`_survey_points_stage`) and the
    time-offset and board-scale models (``motion``,
    :func:`cdpr_calib.motion_calib.motion_models`)."""
    problem = BAProblem(
        cameras,
        intr,
        T_base_cam,
        body_poses,
        used,
        fixed_intrinsics=set(cameras) if fix_intrinsics else set(),
        lens={c: guess.lens.get(c, "opencv") for c in cameras},
        extrinsics_prior_cov=gauge.extrinsics_prior_cov,
        body_prior=gauge.body_prior,
        survey_points=points.survey_points if points else {},
        point_observations=points.observations if points else [],
        motion=motion[0],
        board_scale=motion[1],
    )
    try:
        return bundle_adjust(problem, ba_options, progress=say)
    except BundleAdjustmentError as exc:
        raise CalibrationError(str(exc)) from None


def _trust_checks(cameras: list[str], res: BAResult, lim: TrustLimits, weak: dict[str, str],
                  body_prior: dict[Any, Any] | None = None
                  ) -> tuple[dict[str, dict[str, float]], list[str]]:
    """Stage 5: each camera's figures and the :class:`TrustLimits` it breaks (a camera whose
    extrinsic sigma is too large is named with the views that tie it to the others,
    :func:`cdpr_calib.ba_information.camera_ties`; ``body_prior``: the gauge's surveyed
    boards).

    Returns
    -------
    per_cam : dict
        Camera -> frames, corners, rejected, rms_px, rot_sigma_deg, trans_sigma_mm, fx_px,
        fy_px, weak_intrinsics (0/1) and the 1-sigma of fx, cx, cy (px) and k1.
    problems : list of str
        One sentence per broken limit, naming the camera; empty when trustworthy.
    """
    stats = res.camera_stats()
    ties = camera_ties(res.groups, body_prior or {})
    problems = []
    per_cam: dict[str, dict[str, float]] = {}
    for c in cameras:
        s = stats.get(c, {"frames": 0.0, "corners": 0.0, "rejected": 0.0, "rms_px": float("nan")})
        rot_s, tr_s = camera_sigmas(res, c)
        per_cam[c] = {
            **s,
            "rot_sigma_deg": rot_s,
            "trans_sigma_mm": tr_s,
            "fx_px": float(res.intrinsics[c][0]),
            "fy_px": float(res.intrinsics[c][1]),
        }
        if s["frames"] < lim.min_frames:
            problems.append(f"{c}: board seen in {int(s['frames'])} frames (< {lim.min_frames})")
        if not s["rms_px"] <= lim.max_rms_px:
            problems.append(f"{c}: RMS reprojection {s['rms_px']:.2f} px > {lim.max_rms_px}")
        if rot_s > lim.max_rot_sigma_deg or tr_s > lim.max_trans_sigma_mm:
            problems.append(
                f"{c}: extrinsic 1-sigma {rot_s:.3f} deg / {tr_s:.1f} mm exceeds "
                f"{lim.max_rot_sigma_deg} deg / {lim.max_trans_sigma_mm} mm "
                f"(tied to the others by {tie_corners(ties.get(c, []))} corners only: "
                f"{tie_text(ties.get(c, []))}; add views that link this camera to the others)"
            )
        tot = s["corners"] + s["rejected"]
        if tot > 0 and s["rejected"] / tot > lim.max_rejected_fraction:
            problems.append(f"{c}: {s['rejected'] / tot:.0%} of its corners rejected as outliers")
        sig = np.sqrt(np.clip(np.diag(res.cov_intrinsics[c]), 0.0, None))
        per_cam[c]["weak_intrinsics"] = float(c in weak)
        per_cam[c]["sigma_fx_px"] = float(sig[0])
        per_cam[c]["sigma_cx_px"] = float(sig[2])
        per_cam[c]["sigma_cy_px"] = float(sig[3])
        per_cam[c]["sigma_k1"] = float(sig[4])
    return per_cam, problems


def _note_roles(reader: Any, cameras: list[str], guess: InitialGuess, res: BAResult,
                resolution: dict[str, tuple[int, int]], board_dets: list[BoardDetection],
                layout: TargetLayout, warnings: list[str]) -> None:
    """Stage 5 (roles): the camera roles inferred where none was given
    (:func:`_infer_roles`, set in ``guess``), else the warning for cameras without a role."""
    inferred = _infer_roles(reader, cameras, guess, res, resolution, board_dets, layout)
    if inferred:
        warnings.append(inferred)
    else:
        role_warning = _role_warning(cameras, guess, board_dets, layout)
        if role_warning:
            warnings.append(role_warning)


def _summary(reader: Any, res: BAResult, per_cam: dict[str, dict[str, float]],
             problems: list[str], weak: dict[str, str], images: list[Any],
             board_dets: list[BoardDetection], used: list[Any], warnings: list[str],
             gauge: Gauge, timings: dict[str, float], points: Any = None,
             estimated: dict[str, Any] | None = None) -> dict[str, Any]:
    """Stage 5 (outputs): the calibration summary (:attr:`CalibrationOutput.summary`): per
    camera figures, corner noise, counts, warnings, weak intrinsics, recording, trust
    problems, gauge, surveyed points (where ``points`` is given), the estimated time offsets
    and board scales (``estimated``, :func:`cdpr_calib.motion_calib.motion_summary`) and
    timings (s)."""
    return {
        "cameras": per_cam,
        "sigma_px": res.sigma_px,
        "variance_factor": res.variance_factor,
        "rounds": res.rounds,
        "iterations": res.iterations,
        "n_images": len(images),
        "n_board_views": len(board_dets),
        "n_corners": int(sum(len(g.pixels) for g in used)),
        "n_rejected": int(sum(int((~m).sum()) for m in res.inliers)),
        "warnings": warnings,
        "weak_intrinsics": {c: {"why": weak[c],
                                "sigma_intrinsics": np.sqrt(np.clip(np.diag(
                                    res.cov_intrinsics[c]), 0.0, None)).tolist()}
                            for c in weak},
        "recording": getattr(reader, "sync_report", {"format": "project"}),
        "problems": problems,
        "trustworthy": not problems,
        "gauge": gauge.metadata(),
        **({"survey_points": survey_points_summary(res, points.observations)}
           if points else {}),
        **(estimated or {}),
        **{k: v for k, v in timings.items()},
    }


def run_calibration(
    set_dir: str | Path,
    targets_path: str | Path,
    *,
    init: str | Path | None = None,
    fix_intrinsics: bool = False,
    jobs: int = 1,
    cache_dir: str | Path | None = None,
    detector: DetectorParams | None = None,
    ba_options: BAOptions | None = None,
    limits: TrustLimits | None = None,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    initial_override: dict[str, Any] | None = None,
    roles_from: str | Path | None = None,
    merge_static: bool = True,
    recording: Any = None,
    intrinsics_options: IntrinsicsInitOptions | None = None,
    reference_camera: str | None = None,
    survey: str | Path | None = None,
    motion: MotionOptions | None = None,
) -> CalibrationOutput:
    """Calibrate the rig of an image set (no file is written except the detection cache).

    Parameters
    ----------
    set_dir : path
        A recording in any format of :mod:`cdpr_calib.recordings` (the project's layout,
        EuRoC, image folders, videos, ROS bags, detections files).
    targets_path : path
        ``targets.yaml``.
    init : path, optional
        Kalibr camchain or rig.yaml used as initial guess (intrinsics; extrinsics if given).
    fix_intrinsics : bool
        Keep the intrinsics at their initial values (from ``init`` if given).
    jobs : int
        Detection worker processes.
    cache_dir : path, optional
        Detection cache folder.
    roles_from : path, optional
        A rig.yaml whose camera roles and stereo pairs are copied (nothing else is used).
    merge_static : bool
        Merge each camera's repeated views of a fixed board into one
        (:func:`cdpr_calib.observations.merge_static_detections`), and the frames in which
        the platform did not move into one platform pose
        (:func:`cdpr_calib.observations.merge_still_platform`).
    initial_override : dict, optional
        For benchmarks: ``{"intrinsics": {...}, "T_base_cam": {...}, "body_poses": {...}}``
        replacing the computed initial values.
    recording : RecordingOptions, optional
        Format, bag topics and frame grouping of ``set_dir``
        (:class:`cdpr_calib.recordings.RecordingOptions`).
    intrinsics_options : IntrinsicsInitOptions, optional
        Requirements of the per-camera intrinsics initialisation. A camera whose board corners
        cover less of its image than ``min_coverage`` is not refused: it is initialised with
        a reduced lens model, refined in the bundle adjustment with the other cameras, and
        flagged (``weak_intrinsics`` and the intrinsics' 1-sigma in the summary).
    reference_camera : str, optional
        Relative mode with this camera at the origin (the fixed boards' surveys are then not
        used). Without a fixed board in the targets file the calibration is in relative mode
        anyway, with the best connected camera as the reference
        (:func:`cdpr_calib.gauge.best_connected_camera`).
    survey : path, optional
        Surveyed points (``survey.yaml`` or CSV, :mod:`cdpr_calib.survey`): markers whose
        positions are variables of the BA with their survey as prior. Without a fixed board
        they hold the base frame (relative mode to start, then the points,
        :mod:`cdpr_calib.survey_markers`); with fixed boards they add to them.
    motion : MotionOptions, optional
        Also estimate per-camera time offsets and/or the carried boards' scale
        (:mod:`cdpr_calib.motion_calib`); reported in the summary (``time_offsets``,
        ``board_scale``) and in the rig's metadata.

    Raises
    ------
    CalibrationError

    Notes
    -----
    One function per stage, in order: open the recording and the inputs
    (:func:`_load_targets`, :func:`_open_set`, :func:`_initial_guess`), detect the boards
    (1: :func:`_detect`, :func:`_board_views`, :func:`_solver_inputs`), initialise the
    intrinsics (2: :func:`_init_intrinsics`) and the extrinsics from the camera graph in the
    gauge's frame (3: :func:`_init_extrinsics`, the surveyed points where given
    :func:`_survey_points_stage`, :func:`_note_gauge`,
    :func:`_override_initial`, :func:`_connected_views`), bundle adjustment
    (4: :func:`_bundle_adjust`), trust checks, roles and outputs (5: :func:`_trust_checks`,
    :func:`_note_roles`, :func:`build_rig`, :func:`_summary`).
    """
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    warnings: list[str] = []
    say = log or (lambda _m: None)
    set_dir = Path(set_dir)
    targets = _load_targets(targets_path)
    relative = reference_camera is not None or not targets.fixed
    site_survey = _load_survey(survey) if survey is not None else None
    reader = _open_set(set_dir, recording, Path(cache_dir) / "frames" if cache_dir else None)
    warnings.extend(getattr(reader, "warnings", []))
    guess = _initial_guess(init, roles_from, list(reader.cameras), camera_topics(reader))
    robot_A_base = _robot_drawing_points(reader)
    cameras = list(reader.cameras)

    # 1. detection
    t0 = time.perf_counter()
    images, dets = _detect(reader, cameras, targets, set_dir, detector, cache_dir, jobs, progress)
    timings["detect_s"] = time.perf_counter() - t0
    resolution, board_dets = _board_views(reader, dets, images, cameras, guess, targets_path,
                                          set_dir, detector, warnings, say)
    layout, board_dets = _solver_inputs(targets, relative, board_dets, merge_static)

    # 2. intrinsics
    t0 = time.perf_counter()
    intr, weak = _init_intrinsics(cameras, guess, board_dets, layout, resolution,
                                  intrinsics_options, warnings)
    timings["intrinsics_s"] = time.perf_counter() - t0

    # 3. extrinsics from the camera graph, in the gauge's frame
    t0 = time.perf_counter()
    groups, gauge = _init_extrinsics(cameras, board_dets, layout, intr, guess,
                                     reference_camera, relative)
    points = None
    if site_survey is not None:
        points = _survey_points_stage(gauge, site_survey, reader, cameras, intr, guess,
                                      progress)
        gauge = points.gauge
        warnings.extend(points.warnings)
    _note_gauge(gauge, reference_camera, targets_path, warnings, say)
    intr, T_base_cam, body_poses = _override_initial(initial_override, intr, gauge, groups)
    used = _connected_views(groups, body_poses, warnings)
    timings["init_s"] = time.perf_counter() - t0

    # 4. bundle adjustment
    t0 = time.perf_counter()
    models: tuple[MotionModel | None, BoardScaleModel | None] = (None, None)
    if motion is not None:
        motion_model, scale_model, motion_warn = motion_models(motion, reader, cameras, used)
        models = (motion_model, scale_model)
        warnings.extend(motion_warn)
    res = _bundle_adjust(cameras, intr, T_base_cam, body_poses, used, fix_intrinsics, guess,
                         gauge, ba_options, say, points, models)
    warnings.extend(res.warnings)
    timings["ba_s"] = time.perf_counter() - t0

    # 5. trust checks, roles, rig and summary
    per_cam, problems = _trust_checks(cameras, res, limits or TrustLimits(), weak,
                                      gauge.body_prior)
    _note_roles(reader, cameras, guess, res, resolution, board_dets, layout, warnings)
    rig = build_rig(cameras, resolution, res, guess, per_cam, gauge.metadata())
    estimated = motion_summary(res)
    rig.metadata.update(estimated)
    warnings.extend(motion_warnings(estimated))
    timings["total_s"] = time.perf_counter() - t_start
    summary = _summary(reader, res, per_cam, problems, weak, images, board_dets, used, warnings,
                       gauge, timings, points, estimated)
    return CalibrationOutput(
        cameras,
        resolution,
        dets,
        board_dets,
        layout,
        res,
        rig,
        summary,
        warnings,
        timings,
        robot_A_base,
    )


def build_rig(
    cameras: list[str],
    resolution: dict[str, tuple[int, int]],
    res: BAResult,
    guess: InitialGuess,
    per_cam: dict[str, dict[str, float]],
    gauge: dict[str, Any] | None = None,
) -> Rig:
    """The calibrated rig with covariances (base-frame convention of :class:`CameraModel`).

    ``gauge``: :meth:`cdpr_calib.gauge.Gauge.metadata`, written as the metadata ``frame``
    (what the "base" frame of ``T_base_cam`` is) and ``gauge``."""
    models = []
    for c in cameras:
        lens = lens_model(guess.lens.get(c, "opencv"))
        K, dist = intrinsics_to_K_dist(res.intrinsics[c], lens)
        role, pair = guess.roles.get(c, ("pose", None))
        models.append(
            CameraModel(
                name=c,
                role=role,
                pair=pair,
                model=lens.rig_model,
                resolution=resolution[c],
                K=K,
                dist=dist,
                T_base_cam=res.T_base_cam[c],
                cov_T_base_cam=cov_base_from_body(res.T_base_cam[c], res.cov_T_base_cam[c]),
                cov_intrinsics=res.cov_intrinsics[c],
            )
        )
    meta = {
        "rms_px": {c: per_cam[c]["rms_px"] for c in cameras},
        "frames_used": {c: int(per_cam[c]["frames"]) for c in cameras},
        "corners_used": {c: int(per_cam[c]["corners"]) for c in cameras},
        "corners_rejected": {c: int(per_cam[c]["rejected"]) for c in cameras},
        "sigma_px": res.sigma_px,
        "variance_factor": res.variance_factor,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "tool_version": TOOL_VERSION,
        "method": "ChArUco + calibrateCamera + camera-graph PnP chaining + GTSAM BA (IRLS Huber)",
        "cov_T_base_cam_convention": "base-frame left perturbation (dtheta rad, dt m)",
    }
    if gauge is not None:
        meta["frame"] = gauge["frame"]
        meta["gauge"] = dict(gauge)
    return Rig(models, meta, joint_rig_covariance(res))


def joint_rig_covariance(res: BAResult) -> RigCovariance | None:
    """The BA's joint camera covariance (:attr:`BAResult.cov_joint`, right chart of each
    ``T_base_cam``) in the rig's convention (:mod:`cdpr_calib.rig_covariance`: base-frame
    left perturbation, then the intrinsics); None when the BA did not compute it."""
    if res.cov_joint.size == 0:
        return None
    A = np.zeros_like(res.cov_joint)
    off = 0
    for c, n_i in res.joint_cameras:
        R = res.T_base_cam[c][:3, :3]
        A[off: off + 3, off: off + 3] = R
        A[off + 3: off + 6, off + 3: off + 6] = R
        A[off + 6: off + 6 + n_i, off + 6: off + 6 + n_i] = np.eye(n_i)
        off += 6 + n_i
    cov = A @ res.cov_joint @ A.T
    return RigCovariance(tuple(c for c, _ in res.joint_cameras),
                         tuple(n for _, n in res.joint_cameras), 0.5 * (cov + cov.T))


def summary_table(summary: dict[str, Any]) -> str:
    """The per-camera table printed at the end of ``cdpr calibrate``."""
    lines = [
        f"{'camera':8s} {'frames':>6s} {'corners':>8s} {'rejected':>8s} {'RMS px':>7s} "
        f"{'1s deg':>8s} {'1s mm':>7s} {'fx px':>9s}"
    ]
    for c, s in summary["cameras"].items():
        lines.append(
            f"{c:8s} {int(s['frames']):6d} {int(s['corners']):8d} {int(s['rejected']):8d} "
            f"{s['rms_px']:7.3f} {s['rot_sigma_deg']:8.4f} {s['trans_sigma_mm']:7.2f} "
            f"{s['fx_px']:9.2f}"
        )
    if "gauge" in summary:
        lines.append(f"frame: {summary['gauge']['frame']}")
    for c, w in summary.get("weak_intrinsics", {}).items():
        sig = w["sigma_intrinsics"]
        lines.append(f"{c}: weak intrinsics (estimated with the other cameras' help), 1-sigma "
                     f"fx {sig[0]:.2f} px, cx {sig[2]:.2f} px, cy {sig[3]:.2f} px, k1 {sig[4]:.4f}")
    lines.extend(motion_lines(summary))
    lines.append(
        f"corner noise {summary['sigma_px']:.3f} px, variance factor "
        f"{summary['variance_factor']:.3f}, {summary['n_rejected']} corners rejected, "
        f"{summary['total_s']:.1f} s"
    )
    return "\n".join(lines)


def calibrate_set(
    set_dir: str | Path,
    targets_path: str | Path,
    out_rig: str | Path,
    report_dir: str | Path | None = None,
    jobs: int = 1,
    *,
    init: str | Path | None = None,
    fix_intrinsics: bool = False,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    allow_untrustworthy: bool = False,
    cache_dir: str | Path | None = None,
    roles_from: str | Path | None = None,
    detector: DetectorParams | None = None,
    recording: Any = None,
    reference_camera: str | None = None,
    survey: str | Path | None = None,
    motion: MotionOptions | None = None,
) -> dict[str, Any]:
    """Calibrate ``set_dir`` and write ``out_rig`` (atomically) and the report.

    ``reference_camera``: relative mode with this camera at the origin; ``survey``:
    surveyed points holding the base frame; ``motion``: time offsets and board scale to
    estimate too (:func:`run_calibration`).

    ``detector``: detection settings (default :class:`~cdpr_calib.detect.DetectorParams`);
    ``recording``: format, topics and frame grouping of ``set_dir``
    (:class:`cdpr_calib.recordings.RecordingOptions`).

    The detection cache lives in ``cache_dir`` if given, else ``<report_dir>/cache`` (or
    ``<out_rig>.cache/`` without a report). ``out_rig`` is written only when the calibration
    is complete and trustworthy (or ``allow_untrustworthy``); the report is written in every
    case where a solution exists.

    Returns
    -------
    dict
        The summary (per camera: frames, corners, rejected, rms_px, rot_sigma_deg,
        trans_sigma_mm, fx_px, fy_px; sigma_px, variance_factor, timings, warnings, problems,
        trustworthy, out_rig, report_dir).

    Raises
    ------
    CalibrationError
        Bad input, or an untrustworthy calibration (after writing the report).
    """
    out_rig = Path(out_rig)
    if out_rig.exists() and out_rig.is_dir():
        raise CalibrationError(f"--out {out_rig} is a folder, not a file")
    if out_rig.resolve() == (Path(set_dir) / "rig.yaml").resolve():
        raise CalibrationError(f"--out {out_rig} would overwrite the set's own rig.yaml")
    if cache_dir is not None:
        cache = Path(cache_dir)
    elif report_dir is not None:
        cache = Path(report_dir) / "cache"
    else:
        cache = out_rig.with_name(out_rig.name + ".cache")
    out = run_calibration(
        set_dir,
        targets_path,
        init=init,
        fix_intrinsics=fix_intrinsics,
        jobs=jobs,
        cache_dir=cache,
        roles_from=roles_from,
        progress=progress,
        log=log,
        detector=detector,
        recording=recording,
        reference_camera=reference_camera,
        survey=survey,
        motion=motion,
    )
    summary = out.summary
    if report_dir is not None:
        from .report import write_report

        write_report(out, Path(report_dir))
        summary["report_dir"] = str(report_dir)
    if summary["problems"] and not allow_untrustworthy:
        raise UntrustworthyCalibrationError(
            "calibration not trustworthy, "
            + str(out_rig)
            + " not written: "
            + "; ".join(summary["problems"])
        )
    save_rig(out.rig, out_rig)
    summary["out_rig"] = str(out_rig)
    return summary
