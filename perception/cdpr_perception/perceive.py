"""Offline perception of a whole image set: ``measurements.csv`` (``cdpr perceive``).

CSV layout (one row per frame, empty fields where not measured; cables numbered from 0 as in
the dataset's ``groundtruth/cables.csv``):

- ``frame_id,timestamp_ns,x,y,z,qw,qx,qy,qz``: ``T_base_platform`` (m, unit quaternion);
- ``cov_r_c`` for ``0 <= r <= c < 6``: the upper triangle of the 6x6 pose covariance over
  ``(dtheta_base (rad), dt_base (m))`` (convention of :mod:`cdpr_perception.measurement`);
- per cable i: ``u{i}x,u{i}y,u{i}z`` (``u_A_base``), ``u{i}_cov00,u{i}_cov01,u{i}_cov11`` (rad²,
  in ``tangent_basis(u)``) and ``u{i}_reason`` (why it is missing);
- ``pose_message``: per-camera diagnostics of frames without a pose;
- ``skipped_images``: every image of the frame that could not be used (camera, frame, file and
  why: unreadable, truncated, wrong size), also when the pose was measured without it.

The set is any recording of :mod:`cdpr_calib.recordings` (the project's layout, EuRoC, image
folders, videos, ROS bags); recordings other than the project's need ``rig_path`` and
``targets_path``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cdpr_core.atomic_io import write_text_atomic
from cdpr_core.executor import Executor, executor_scope
from cdpr_core.types import FloatArray
from cdpr_perception.cable_prior import PerceptionPriors
from cdpr_perception.frame_processor import FrameExtras, FrameProcessor, ProcessorConfig
from cdpr_perception.measurement import CableObservation, Measurement

COV_INDEX = [(r, c) for r in range(6) for c in range(r, 6)]


class PerceptionError(ValueError):
    """A set, rig or targets file that perception cannot use; the message says why."""


def csv_header(n_cables: int) -> list[str]:
    """Column names of ``measurements.csv``."""
    h = ["frame_id", "timestamp_ns", "x", "y", "z", "qw", "qx", "qy", "qz"]
    h += [f"cov_{r}_{c}" for r, c in COV_INDEX]
    for i in range(n_cables):
        h += [f"u{i}x", f"u{i}y", f"u{i}z", f"u{i}_cov00", f"u{i}_cov01", f"u{i}_cov11",
              f"u{i}_reason"]
    h.append("pose_message")
    h.append("skipped_images")
    return h


SourceArgs = tuple[Any, Any, Any]
"""(targets_path, recording options, scratch folder) of :func:`open_set`."""


SKIPPED = "skipped image "
"""Prefix of a camera diagnostic whose image was not used (see ``load_frame``)."""


def skipped_images(frame_id: int, m: Measurement) -> list[str]:
    """The frame's skipped images, ``"<camera> frame <id>: skipped image <file>: <why>"``."""
    out: list[str] = []
    for d in m.cameras:
        if d.message.startswith(SKIPPED):
            e = f"{d.camera} frame {frame_id}: {d.message}"
            if e not in out:
                out.append(e)
    return out


def _g(v: float) -> str:
    return repr(float(v))


def measurement_row(frame_id: int, m: Measurement, n_cables: int) -> list[str]:
    """One CSV row (see module docstring)."""
    row = [str(frame_id), str(m.timestamp_ns)]
    if m.pose_valid and m.T_base_platform is not None and m.cov_pose is not None:
        T = m.T_base_platform
        q = Rotation.from_matrix(T[:3, :3]).as_quat()  # x y z w
        row += [_g(v) for v in T[:3, 3]] + [_g(q[3]), _g(q[0]), _g(q[1]), _g(q[2])]
        row += [_g(m.cov_pose[r, c]) for r, c in COV_INDEX]
    else:
        row += [""] * (7 + len(COV_INDEX))
    cables = list(m.cables) + [CableObservation(None, None, "not measured")] * (
        n_cables - len(m.cables))
    for c in cables[:n_cables]:
        if c.u_A_base is not None and c.cov_tangent is not None:
            row += [_g(v) for v in c.u_A_base]
            row += [_g(c.cov_tangent[0, 0]), _g(c.cov_tangent[0, 1]), _g(c.cov_tangent[1, 1]),
                    ""]
        else:
            row += [""] * 6 + [c.reason]
    msgs = "; ".join(f"{d.camera}: {d.message}" for d in m.cameras if d.message)
    row.append("" if m.pose_valid else msgs)
    row.append("; ".join(skipped_images(frame_id, m)))
    return row


def read_measurements_csv(path: str | Path) -> dict[int, Measurement]:
    """Read ``measurements.csv`` back: ``frame_id -> Measurement`` (no camera diagnostics)."""
    out: dict[int, Measurement] = {}
    with open(path, newline="") as f:
        rd = csv.DictReader(f)
        if rd.fieldnames is None or rd.fieldnames[:9] != csv_header(0)[:9]:
            raise PerceptionError(f"{path}: not a measurements.csv (header {rd.fieldnames})")
        k = sum(1 for n in rd.fieldnames if n.endswith("_reason"))
        for line, r in enumerate(rd, start=2):
            try:
                fid = int(r["frame_id"])
                T = cov = None
                if r["x"]:
                    T = np.eye(4)
                    q = [float(r[n]) for n in ("qx", "qy", "qz", "qw")]
                    T[:3, :3] = Rotation.from_quat(q).as_matrix()
                    T[:3, 3] = [float(r[n]) for n in ("x", "y", "z")]
                    cov = np.zeros((6, 6))
                    for a, b in COV_INDEX:
                        cov[a, b] = cov[b, a] = float(r[f"cov_{a}_{b}"])
                cables = []
                for i in range(k):
                    if r[f"u{i}x"]:
                        u = np.array([float(r[f"u{i}{a}"]) for a in "xyz"])
                        c00, c01, c11 = (float(r[f"u{i}_cov{s}"]) for s in ("00", "01", "11"))
                        cables.append(CableObservation(u, np.array([[c00, c01], [c01, c11]])))
                    else:
                        cables.append(CableObservation(None, None, r[f"u{i}_reason"]))
            except (KeyError, ValueError) as exc:
                raise PerceptionError(f"{path} line {line}: {exc}") from None
            out[fid] = Measurement(int(r["timestamp_ns"]), T, cov, cables)
    return out


# --------------------------------------------------------------------------- set access


def open_set(set_dir: str | Path, rig_path: str | Path | None,
             targets_path: str | Path | None = None, recording: Any = None,
             scratch: str | Path | None = None) -> tuple[Any, list[Any], Any, list[str]]:
    """Reader, rig cameras present in the set, targets and warnings.

    ``targets_path``: the targets file (default: the set's ``targets.yaml``); ``recording``:
    :class:`cdpr_calib.recordings.RecordingOptions` of ``set_dir``; ``scratch``: where bags and
    videos are decoded.

    The set's ``robot.yaml`` is not read here: the robot's priors come from the caller
    (:class:`~cdpr_perception.cable_prior.PerceptionPriors`, e.g.
    ``cdpr_servo.perception_cable_prior.priors_of_set``).

    Raises PerceptionError when the set cannot be read, or when the rig and the set share no
    pose camera.
    """
    from cdpr_calib.image_set import DatasetError
    from cdpr_calib.recordings import RecordingOptions, open_recording
    from cdpr_calib.rig_io import RigFileError, load_rig
    from cdpr_calib.targets import TargetFileError, load_targets

    opts = recording or RecordingOptions()
    try:
        reader = open_recording(set_dir, fmt=opts.fmt, topics=opts.topics, sync=opts.sync,
                                scratch=scratch)
        rig = reader.rig() if rig_path is None else load_rig(rig_path)
        targets = reader.targets() if targets_path is None else load_targets(targets_path)
    except (DatasetError, RigFileError, TargetFileError) as exc:
        raise PerceptionError(str(exc)) from None
    warnings: list[str] = list(getattr(reader, "warnings", []))
    rig_name = "the set's rig.yaml" if rig_path is None else str(rig_path)
    missing = [n for n in rig.names if n not in reader.cameras]
    extra = [n for n in reader.cameras if n not in rig.names]
    for n in missing:
        warnings.append(f"camera {n} of {rig_name} has no images in {set_dir}: ignored")
    for n in extra:
        warnings.append(f"camera {n} of {set_dir} is not in {rig_name}: ignored")
    cams = [c for c in rig.cameras if c.name in reader.cameras]
    if not any(c.role == "pose" for c in cams):
        raise PerceptionError(
            f"{rig_name} does not match {set_dir}: no pose camera in common (rig: {rig.names}, "
            f"set: {reader.cameras})")
    return reader, cams, targets, warnings


def rig_covariance_of(rig_path: str | Path | None) -> Any:
    """The joint camera covariance of the rig file ``rig_path``
    (:attr:`cdpr_calib.rig_io.Rig.joint_covariance`: a calibrated rig's), None for the set's
    own rig or a rig without one; :class:`PerceptionError` when the file does not load."""
    from cdpr_calib.rig_io import RigFileError, load_rig

    if rig_path is None:
        return None
    try:
        return load_rig(rig_path).joint_covariance
    except RigFileError as exc:
        raise PerceptionError(str(exc)) from None


def load_frame(reader: Any, cams: list[Any], frame_id: int
               ) -> tuple[dict[str, NDArray[np.uint8] | None], int, dict[str, str]]:
    """Images of one frame (None where missing or unusable), timestamp (ns) and per-camera
    load errors: ``"missing image"``, or ``"skipped image <file>: <why>"`` for an image that
    cannot be decoded (truncated, not an image) or is not of the rig's size."""
    from cdpr_calib.image_set import DatasetError
    from cdpr_perception.cameras import cam_resolution

    imgs: dict[str, NDArray[np.uint8] | None] = {}
    errors: dict[str, str] = {}
    ts = 0
    origin = getattr(reader, "origin", None)
    for c in cams:
        if not reader.has_image(c.name, frame_id):
            imgs[c.name] = None
            errors[c.name] = "missing image"
            continue
        where = origin(c.name, frame_id) if origin else str(reader.entry(c.name, frame_id).path)
        try:
            img = reader.image(c.name, frame_id)
            ts = ts or reader.timestamp_ns(c.name, frame_id)
        except DatasetError:
            imgs[c.name] = None
            errors[c.name] = (f"{SKIPPED}{where}: cannot decode the image (truncated or not "
                              "an image)")
            continue
        w, h = cam_resolution(c)
        if img.shape[:2] != (h, w):
            imgs[c.name] = None
            errors[c.name] = (f"{SKIPPED}{where}: it is {img.shape[1]}x{img.shape[0]} px, the "
                              f"rig says {w}x{h}")
            continue
        imgs[c.name] = img
    return imgs, ts, errors


def with_home_prior(config: ProcessorConfig | None,
                    home_T_base_platform: FloatArray | None) -> ProcessorConfig:
    """``config`` (or the default) with the robot's home pose ``home_T_base_platform`` (4, 4,
    base frame, m; None: none) as the first frame's prior for marker-free tracking, unless one
    is set. ``config`` itself is modified and returned."""
    cfg = config or ProcessorConfig()
    if cfg.initial_pose is None and home_T_base_platform is not None:
        cfg.initial_pose = np.asarray(home_T_base_platform, dtype=np.float64)
    return cfg


def _n_cables(priors: PerceptionPriors) -> int:
    return 0 if priors.cables is None else int(priors.cables.n_cables)


def iter_measurements(
    set_dir: str | Path, rig_path: str | Path | None, frames: list[int] | None = None,
    config: ProcessorConfig | None = None, priors: PerceptionPriors | None = None,
    source: SourceArgs | None = None,
) -> Iterator[tuple[int, Measurement, FrameExtras]]:
    """Process frames in order with one tracking processor; yields (frame_id, meas, extras).

    ``priors``: the robot's cable prior (None: no cable tangents) and home pose (the first
    frame's tracking prior unless ``config`` sets one). ``source``: targets file, recording
    options and scratch folder of a recording that is not in the project's layout.
    """
    priors = priors or PerceptionPriors()
    reader, cams, targets, _ = open_set(set_dir, rig_path, *(source or ()))
    fp = FrameProcessor(cams, targets, priors.cables,
                        with_home_prior(config, priors.home_T_base_platform),
                        rig_covariance=rig_covariance_of(rig_path))
    try:
        for fid in reader.frames() if frames is None else frames:
            imgs, ts, errors = load_frame(reader, cams, fid)
            m, ex = fp.process(imgs, ts)
            for d in m.cameras:
                if d.camera in errors:
                    d.message = errors[d.camera]
            yield fid, m, ex
    finally:
        fp.close()  # worker threads, the online refinement's process


def _chunk_rows(args: tuple[str, str | None, list[int], PerceptionPriors, SourceArgs | None],
                config: ProcessorConfig | None = None,
                degraded: list[dict[str, Any]] | None = None) -> list[list[str]]:
    """Rows of ``frames``; the frames whose measurement is degraded (the camera health
    monitor excluded a camera) are appended to ``degraded``."""
    set_dir, rig_path, frames, priors, source = args
    k = _n_cables(priors)
    rows = []
    for fid, m, _ in iter_measurements(set_dir, rig_path, frames, config, priors=priors,
                                       source=source):
        if m.degraded and degraded is not None:
            degraded.append({"frame_id": int(fid), "cameras": list(m.degraded_cameras)})
        rows.append(measurement_row(fid, m, k))
    return rows


def _cable_chunk(shared: tuple[str, str | None, PerceptionPriors, SourceArgs | None],
                 items: list[tuple[int, Measurement]]) -> list[list[str]]:  # fmt: skip
    """Rows of frames whose pose is already measured: only the cables are measured here."""
    set_dir, rig_path, priors, source = shared
    reader, cams, targets, _ = open_set(set_dir, rig_path, *(source or ()))
    k = _n_cables(priors)
    fp = FrameProcessor(cams, targets, priors.cables, ProcessorConfig())
    rows = []
    for fid, m in items:
        imgs, _, errors = load_frame(reader, cams, fid)
        cables, diags = fp.measure_cables(imgs, m.T_base_platform if m.pose_valid else None)
        for d in diags:
            if d.camera in errors:
                d.message = errors[d.camera]
        m.cables = cables
        m.cameras = list(m.cameras) + diags
        rows.append(measurement_row(fid, m, k))
    return rows


def perceive_set(set_dir: str | Path, rig_path: str | Path | None, out_csv: str | Path,
                 jobs: int = 1, log: Callable[[str], None] | None = None,
                 priors: PerceptionPriors | None = None, *,
                 targets_path: str | Path | None = None,
                 recording: Any = None,
                 executor: Executor | None = None,
                 monitor_cameras: bool = False, online_refine_every: int = 0
                 ) -> dict[str, Any]:  # fmt: skip
    """Measure every frame of a set and write ``out_csv`` atomically.

    ``priors``: the robot's cable prior (None: no cable tangents, ``measurements.csv`` without
    cable columns), home pose and warnings (logged and returned after the set's own), e.g.
    ``cdpr_servo.perception_cable_prior.priors_of_set(set_dir)``. ``jobs > 1``: the pose is
    tracked sequentially over all frames (tracking needs the previous pose; a chunk starting
    cold could lock onto a wrong prior), then the cables, the expensive part, are measured in
    ``jobs`` processes over contiguous chunks (the cable prior is pickled to them). Returns a
    summary (frames, poses, cables measured, warnings, skipped images). Every skipped image
    (camera, frame, file, why) is logged and written in the ``skipped_images`` column.

    ``targets_path`` and ``recording`` (:class:`cdpr_calib.recordings.RecordingOptions`): for
    recordings in another layout than the project's; bags and videos are decoded once into a
    temporary folder.

    ``monitor_cameras``: run the camera health monitor on the pose cameras
    (``ProcessorConfig.monitor_cameras``): a camera moved against the rig is left out of the
    pose while it is re-estimated; the summary lists the degraded frames and their cameras.
    ``online_refine_every > 0``: refine the rig in the background every that many frames
    (``ProcessorConfig.online_refine_every``; the rig needs its covariances).
    """
    import tempfile

    with tempfile.TemporaryDirectory(prefix="cdpr-perceive-") as scratch:
        return _perceive_set(set_dir, rig_path, out_csv, jobs, log, priors,
                             (targets_path, recording, scratch), executor,
                             ProcessorConfig(monitor_cameras=monitor_cameras,
                                             online_refine_every=online_refine_every))


def _perceive_set(set_dir: str | Path, rig_path: str | Path | None, out_csv: str | Path,
                  jobs: int, log: Callable[[str], None] | None, priors: PerceptionPriors | None,
                  source: SourceArgs, executor: Executor | None = None,
                  loop: ProcessorConfig | None = None) -> dict[str, Any]:
    log = log or (lambda s: print(s, file=sys.stderr))
    priors = priors or PerceptionPriors()
    loop = loop or ProcessorConfig()
    reader, _, _, warnings = open_set(set_dir, rig_path, *source)
    warnings += priors.warnings
    for w in warnings:
        log(f"warning: {w}")
    k = _n_cables(priors)
    frames = reader.frames()
    rig_s = None if rig_path is None else str(rig_path)
    degraded: list[dict[str, Any]] = []
    with executor_scope(jobs, executor) as ex:
        if (ex.jobs <= 1 and ex.kind == "local") or len(frames) < 2:
            rows = _chunk_rows((str(set_dir), rig_s, frames, priors, source),
                               dataclasses.replace(loop), degraded)
        else:
            poses = [(fid, m) for fid, m, _ in
                     iter_measurements(set_dir, rig_path, frames,
                                       dataclasses.replace(loop, cables=False),
                                       priors, source)]  # fmt: skip
            degraded += [{"frame_id": int(fid), "cameras": list(m.degraded_cameras)}
                         for fid, m in poses if m.degraded]
            n = min(ex.jobs, len(frames))
            chunks = [[poses[i] for i in c] for c in np.array_split(np.arange(len(poses)), n)]
            rows = []
            for res in ex.map(_cable_chunk, chunks, shared=(str(set_dir), rig_s, priors, source)):
                if not res.ok:
                    raise RuntimeError(f"cable measurement failed: {res.error}\n"
                                       f"{res.traceback or ''}")  # fmt: skip
                rows.extend(res.value)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(csv_header(k))
    writer.writerows(rows)
    write_text_atomic(out_csv, buf.getvalue())
    skipped = [e for r in rows if r[-1] for e in r[-1].split("; ")]
    for e in skipped:
        log(f"warning: {e}")
    n_pose = sum(1 for r in rows if r[2])
    n_cab = sum(1 for r in rows for i in range(k) if r[2 + 7 + len(COV_INDEX) + 7 * i])
    return {"frames": len(rows), "poses": n_pose, "cable_tangents": n_cab,
            "cables": k, "warnings": warnings, "skipped_images": skipped,
            "recording": getattr(reader, "sync_report", {"format": "project"}),
            "out": str(out_csv),
            **({"degraded_frames": degraded} if loop.monitor_cameras else {})}
