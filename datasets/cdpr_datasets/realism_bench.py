"""What each imperfection of a real site costs: calibration, pose and tangent error.

One small calibration set and one short sequence of the CoGiRo site (by default half
resolution, the 4 pose cameras and stereo pair 0) are rendered *once* per board shape
(radiance and depth of every image); every variant then runs the sensor chain on those same
radiances with its own knobs and ships its own ``targets.yaml``:

- ``clean``: no noise (the reference of every ratio);
- ``noise``: the ``ideal`` sensor's shot and read noise and vignetting;
- one variant per knob of the ``nominal`` preset, alone on top of ``clean``: ``defocus``
  (thin-lens depth of field), ``illumination`` (gain and gradient changes between frames),
  ``jpeg``, ``survey`` (the fixed boards' surveyed poses, their sigma stated in
  ``targets.yaml``), ``survey_exact`` (the same poses without a sigma: the calibration takes
  them as exact), ``bow`` (the hand-held board bowed; rendered separately);
- ``nominal``: everything together;
- sources the ``nominal`` preset leaves out (they are properties of the recording, not of
  the site's images), each alone on top of ``clean``: ``time_offset`` (free-running cameras
  whose clocks are a few ms apart, while the carried board moves), ``jitter`` (each camera's
  capture delay drawn per frame, :mod:`cdpr_datasets.trigger_jitter`) and ``board_scale``
  (the carried board printed slightly too large). For the first two, each carried-board view
  is the board passing through the planned pose at the frame's time stamp at a hand-carried
  speed (:func:`moving_view_twists`), so the truth is ``clean``'s and only what a late
  camera sees differs. The calibration does not estimate offsets or scale (its default):
  the rows are the cost of leaving them unmodelled.

Each variant's calibration set is calibrated (``cdpr_calib.pipeline.run_calibration``,
intrinsics fixed at their true values, so that a small set suffices and the figures are the
extrinsics'; the bundle adjustment starts from the true rig, so the figures are those of its
optimum, not of the initialisation) and its sequence perceived with the rig
so calibrated (``cdpr_perception.bench``): camera rotation and centre errors, RMS
reprojection residual, platform pose and cable tangent errors, each beside its ratio to
``clean``. Same seed, frames and noise-free radiance everywhere, so the ratios isolate the
knob.
"""

from __future__ import annotations

import tempfile
import time
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from cdpr_calib.rig_io import save_rig
from cdpr_core.progress import progress_bar
from cdpr_core.types import FloatArray
from cdpr_datasets.dataset_io import DatasetWriter, encode_png
from cdpr_datasets.frame_effects import frame_sensor_image, jpeg_roundtrip
from cdpr_datasets.make_sets import (
    FramePlan,
    SetSpec,
    cable_truth,
    calibration_plan,
    frame_state,
    scaled_carried_board,
    sequence_plan,
    sync_truth,
)
from cdpr_datasets.render import NOISE_PRESETS, CameraRenderer, SensorParams
from cdpr_datasets.scene import build_static_scene
from cdpr_datasets.sensor_model import gain_map, sensor_to_dict
from cdpr_datasets.site_errors import SITE_ERROR_PRESETS, SiteErrors, surveyed_targets
from cdpr_datasets.site_presets import load_site_preset, site_to_dict
from cdpr_datasets.trigger_jitter import capture_jitter_s
from cdpr_servo.robot import load_robot, robot_to_dict


@dataclass(frozen=True)
class Variant:
    """One row of the cost table: a sensor and the site errors its sets ship."""

    name: str
    sensor: SensorParams
    errors: SiteErrors
    what: str
    time_offset_s: dict[str, float] | None = None
    """Per camera: its images are taken this much after their time stamp [s]."""
    jitter_s: float = 0.0
    """1-sigma of each camera's capture delay per frame [s]."""
    board_scale: float = 1.0
    """Printed size of the carried board over its ``targets.yaml`` size."""

    def delay_s(self, camera: str, cam_index: int, frame_id: int, seed: int) -> float:
        """When camera ``camera`` takes its image of frame ``frame_id``, after the stamp [s]."""
        return (self.time_offset_s or {}).get(camera, 0.0) + \
            capture_jitter_s(seed, frame_id, cam_index, self.jitter_s)

    def render_key(self, targets: Any) -> tuple[tuple[tuple[str, float], ...], float]:
        """What the carried board looks like: its bow per board and its printed scale."""
        return tuple(sorted(self.errors.bow_m(targets).items())), self.board_scale


TIME_OFFSET_MS = 5.0
"""Half-range of the ``time_offset`` variant's offsets [ms]: free-running cameras whose
images are stamped on arrival at the host, transfer latencies a few ms apart (an
assumption; a hardware-triggered rig has none)."""
JITTER_MS = 1.0
"""The ``jitter`` variant's 1-sigma [ms]: a software trigger through the host and the
network (an assumption; GenICam and FLIR's notes say software triggers are not time
accurate; a hardware trigger's jitter is at most one sensor line time, 10-60 us)."""
BOARD_SCALE = 1.002
"""The ``board_scale`` variant's printed scale: 0.2 % too large (printers scale by
0.1-0.5 %, :mod:`cdpr_calib.ba_motion`)."""
WAND_SPEED = ((0.2, 0.4), (0.2, 0.3))
"""Speed of the moving carried board in the offset and jitter variants: [m/s], [rad/s]."""


def time_offsets(cameras: list[str], seed: int, half_range_s: float) -> dict[str, float]:
    """The ``time_offset`` variant's offsets: the first camera 0, the others uniform in
    ``+-half_range_s`` [s], seeded."""
    rng = np.random.default_rng([seed, 0x0FF])
    return {c: 0.0 if i == 0 else float(rng.uniform(-half_range_s, half_range_s))
            for i, c in enumerate(cameras)}  # fmt: skip


def moving_view_twists(plans: list[FramePlan], seed: int
                       ) -> dict[int, tuple[FloatArray, FloatArray]]:  # fmt: skip
    """Per frame with a carried board: the board's linear [m/s, base frame] and angular
    [rad/s, board frame] velocity through its planned pose, random directions, speeds in
    :data:`WAND_SPEED`, seeded per frame."""
    out = {}
    for pl in plans:
        if not pl.boards:
            continue
        rng = np.random.default_rng([seed, 0xB0A, pl.frame_id])
        dirs = rng.normal(size=(2, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        out[pl.frame_id] = (dirs[0] * rng.uniform(*WAND_SPEED[0]),
                            dirs[1] * rng.uniform(*WAND_SPEED[1]))
    return out


def moved_board(T_base_board: FloatArray, twist: tuple[FloatArray, FloatArray], dt_s: float
                ) -> FloatArray:  # fmt: skip
    """The board ``dt_s`` [s] after it passes through ``T_base_board`` at constant velocity
    ``twist`` (:func:`moving_view_twists`)."""
    T = np.array(T_base_board, dtype=float)
    T[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(twist[1] * dt_s).as_matrix()
    T[:3, 3] += twist[0] * dt_s
    return T


def variants(base: str = "clean", full: str = "nominal") -> list[Variant]:
    """The benchmark's variants: ``base``, sensor noise, each knob of ``full`` alone, all."""
    b = NOISE_PRESETS[base]
    f = NOISE_PRESETS[full]
    nom = NOISE_PRESETS["ideal"]
    site = SITE_ERROR_PRESETS[full]
    none = SiteErrors()
    noise = replace(b, shot_noise=nom.shot_noise, read_noise_e=nom.read_noise_e,
                    vignetting=nom.vignetting)  # fmt: skip
    return [
        Variant(base, b, none, "no noise, lens PSF 0.8 px, 8 bits"),
        Variant("noise", noise, none, "shot + read noise, vignetting (the ideal sensor)"),
        Variant("defocus", replace(b, f_number=f.f_number, focus_pose_m=f.focus_pose_m,
                                   focus_stereo_m=f.focus_stereo_m, focus_m=f.focus_m),
                none, f"thin lens f/{f.f_number:g}, focus {f.focus_pose_m:g} m (pose), "
                f"{f.focus_stereo_m:g} m (stereo)"),  # fmt: skip
        Variant("illumination", replace(b, illum_gain_sigma=f.illum_gain_sigma,
                                        illum_gradient=f.illum_gradient), none,
                f"gain {100 * f.illum_gain_sigma:g} %, gradient {100 * f.illum_gradient:g} % "
                "per frame"),  # fmt: skip
        Variant("jpeg", replace(b, jpeg_quality=f.jpeg_quality), none,
                f"JPEG quality {f.jpeg_quality}"),
        Variant("survey", b, SiteErrors(survey_sigma_mm=site.survey_sigma_mm),
                f"fixed boards surveyed at {site.survey_sigma_mm:g} mm per corner"),
        Variant("survey_exact", b, SiteErrors(survey_sigma_mm=site.survey_sigma_mm,
                                              state_survey_sigma=False),
                "the same survey, taken as exact (no sigma in targets.yaml)"),
        Variant("bow", b, SiteErrors(board_bow_mm=site.board_bow_mm),
                f"hand-held board bowed {site.board_bow_mm:g} mm"),
        Variant(full, f, site, "all of the above together"),
        Variant("time_offset", b, none, f"free-running cameras, offsets within "
                f"+-{TIME_OFFSET_MS:g} ms, board moving 0.2-0.4 m/s (not in {full})",
                time_offset_s={}),  # filled per rig by run_realism_bench
        Variant("jitter", b, none, f"trigger jitter {JITTER_MS:g} ms per camera and frame, "
                f"board moving 0.2-0.4 m/s (not in {full})", jitter_s=1e-3 * JITTER_MS),
        Variant("board_scale", b, none, f"carried board printed {100 * (BOARD_SCALE - 1):g} % "
                f"large (not in {full})", board_scale=BOARD_SCALE),
    ]


def _write_sets(kind: str, rig: Any, targets: Any, site: Any, robot: Any,
                plans: list[FramePlan], vs: list[Variant], roots: dict[str, Path], seed: int,
                cam_index: dict[str, int], progress: bool) -> None:  # fmt: skip
    """Render every image once per board shape (noise-free radiance and depth) and write it
    through each variant's sensor chain into that variant's set (the layout of ``make_set``).
    """
    from cdpr_calib.targets import targets_to_dict

    cables = [cable_truth(robot, pl.T_base_platform) for pl in plans]
    states = [frame_state(robot, pl.T_base_platform, pl.boards, cs)
              for pl, cs in zip(plans, cables, strict=True)]  # fmt: skip
    twists = moving_view_twists(plans, seed)
    keys = {v.name: v.render_key(targets) for v in vs}
    scenes = {k: build_static_scene(site, scaled_carried_board(targets, k[1]), bow_m=dict(k[0]))
              for k in set(keys.values())}  # fmt: skip
    bar = progress_bar(total=len(plans) * len(rig.names), desc=f"rendering {kind}",
                       unit="img", enabled=progress)  # fmt: skip
    with ExitStack() as stack:
        writers = {v.name: stack.enter_context(DatasetWriter(roots[v.name], kind, rig.names,
                                                             overwrite=True)) for v in vs}
        for v in vs:
            w = writers[v.name]
            w.write_rig(rig)
            w.write_targets(surveyed_targets(targets, v.errors,
                                             np.random.default_rng([seed, 0x5E5])))
            if v.errors.any:
                w.write_yaml("groundtruth/targets.yaml", targets_to_dict(targets))
            if kind == "calibration" and (v.time_offset_s or v.jitter_s or v.board_scale != 1):
                spec = SetSpec(kind=kind, seed=seed, camera_time_offset_s=v.time_offset_s,
                               board_scale=v.board_scale, trigger_jitter_s=v.jitter_s)
                w.write_yaml("sync_truth.yaml", sync_truth(spec, rig.names, cam_index,
                                                           [pl.frame_id for pl in plans]))
            w.write_robot(robot_to_dict(robot))
            w.write_yaml("site.yaml", site_to_dict(site))
        base_key = keys[vs[0].name]
        for cam in rig.cameras:
            rend = {k: CameraRenderer(cam, sc, NOISE_PRESETS["clean"]) for k, sc in scenes.items()}
            gains = {v.name: gain_map(v.sensor, cam.width, cam.height) for v in vs}
            ci = cam_index[cam.name]
            for pl, st, cs in zip(plans, states, cables, strict=True):
                # one radiance per distinct image: the board's look and when this camera saw it
                radiance: dict[tuple[Any, float], tuple[Any, Any]] = {}
                for v in vs:
                    if pl.boards:
                        look, dt = keys[v.name], v.delay_s(cam.name, ci, pl.frame_id, seed)
                    else:  # without the carried board every variant's image is the same
                        look, dt = base_key, 0.0
                    if (look, dt) not in radiance:
                        own = st if dt == 0.0 else frame_state(
                            robot, pl.T_base_platform,
                            [(n, moved_board(T, twists[pl.frame_id], dt)) for n, T in pl.boards],
                            cs)
                        radiance[(look, dt)] = rend[look].radiance(own)
                    rad, depth = radiance[(look, dt)]
                    rng = np.random.default_rng([seed, pl.frame_id, cam_index[cam.name]])
                    img = frame_sensor_image(v.sensor, cam, rad, depth, gains[v.name], rng)
                    img = jpeg_roundtrip(img, v.sensor.jpeg_quality)
                    png = encode_png(img, f"frame {pl.frame_id} of {cam.name}")
                    w = writers[v.name]
                    w.image_path(cam.name, pl.frame_id).write_bytes(png)
                    w.record_image(cam.name, pl.frame_id, pl.timestamp_ns)
                bar.update(1)
        bar.close()
        for v in vs:
            w = writers[v.name]
            for pl in plans:
                cs = cable_truth(robot, pl.T_base_platform)
                w.add_platform(pl.frame_id, pl.T_base_platform)
                w.add_cables(pl.frame_id, cs.u_A_base, cs.tension_A_N, cs.tension_B_N,
                             cs.length_m)  # fmt: skip
                if kind == "calibration":
                    for name, T in pl.boards:
                        w.add_board(pl.frame_id, name, T)
                    for pb in targets.platform:
                        w.add_board(pl.frame_id, pb.board,
                                    pl.T_base_platform @ pb.T_platform_board)  # fmt: skip
            w.set_manifest(generator={"name": "cdpr_datasets.realism_bench",
                                      "variant": v.name, "seed": seed, "frames": len(plans),
                                      "sensor": sensor_to_dict(v.sensor),
                                      "site_errors": v.errors.to_dict(),
                                      "camera_time_offset_s": dict(v.time_offset_s or {}),
                                      "trigger_jitter_s": v.jitter_s,
                                      "board_scale": v.board_scale},
                           description=f"realism benchmark, variant {v.name}")  # fmt: skip


def _calibrate(set_dir: Path, rig_out: Path, cache: Path) -> dict[str, Any]:
    from cdpr_calib.bench import camera_errors, summarise
    from cdpr_calib.image_set import DatasetReader
    from cdpr_calib.pipeline import run_calibration

    out = run_calibration(set_dir, set_dir / "targets.yaml", init=set_dir / "rig.yaml",
                          fix_intrinsics=True, jobs=1, cache_dir=cache)  # fmt: skip
    save_rig(out.rig, rig_out)
    gt = DatasetReader(set_dir, check_files=False).rig()
    res = out.result
    T_true = {c.name: c.T_base_cam for c in gt.cameras if c.name in out.cameras}
    intr = {c.name: c.intrinsics for c in gt.cameras if c.name in out.cameras}
    per = camera_errors(res.T_base_cam, res.intrinsics, T_true, intr)
    stats = res.camera_stats()
    rms = [float(stats[c]["rms_px"]) for c in per]
    s = summarise(per)
    return {"rot_err_deg_median": s["rot_err_deg_median"], "rot_err_deg_max": s["rot_err_deg_max"],
            "centre_err_mm_median": s["trans_err_mm_median"],
            "centre_err_mm_max": s["trans_err_mm_max"],
            "rms_px_median": float(np.median(rms)), "rms_px_max": float(np.max(rms)),
            "sigma_px": float(res.sigma_px)}  # fmt: skip


def _perceive(seq_dir: Path, rig: Path) -> dict[str, Any]:
    from cdpr_perception.bench import run_perception_bench
    from cdpr_servo.perception_cable_prior import priors_of_set

    out = run_perception_bench(seq_dir, rig, priors=priors_of_set(seq_dir))
    return {k: out.get(k) for k in ("pose_trans_err_mm_mean", "pose_rot_err_deg_mean",
                                    "tangent_err_deg_mean", "pose_detect_rate",
                                    "tangent_detect_rate")}  # fmt: skip


RATIO_KEYS = ("rot_err_deg_median", "centre_err_mm_median", "rms_px_median",
              "pose_trans_err_mm_mean", "pose_rot_err_deg_mean", "tangent_err_deg_mean")


DEFAULT_CAMERAS = ("cam00", "cam01", "cam02", "cam03", "cam04", "cam05")
"""The benchmark's cameras: the 4 pose cameras and stereo pair 0 (cables 0 and 1)."""


def run_realism_bench(resolution_scale: float = 0.5, calibration_frames: int = 16,
                      sequence_frames: int = 4, seed: int = 0, only: list[str] | None = None,
                      work_dir: str | Path | None = None, progress: bool = True,
                      cameras: list[str] | None = None, stage: str = "all"
                      ) -> dict[str, Any]:  # fmt: skip
    """Render once, run every variant; returns the JSON-ready table (rows in order).

    ``stage``: ``render`` (write the sets into ``work_dir`` only), ``measure`` (calibrate
    and perceive the sets already in ``work_dir``) or ``all``.
    """
    if stage not in ("all", "render", "measure"):
        raise ValueError(f"stage must be all, render or measure, got '{stage}'")
    if stage != "all" and work_dir is None:
        raise ValueError(f"stage '{stage}' needs a work folder")
    t0 = time.perf_counter()
    robot = load_robot("cogiro")
    rig_full, targets, site = load_site_preset("cogiro-12")
    names = list(cameras or DEFAULT_CAMERAS)
    unknown = [n for n in names if n not in rig_full.names]
    if unknown:
        raise ValueError(f"unknown cameras {unknown}; the rig has {rig_full.names}")
    cam_index = {c: i for i, c in enumerate(rig_full.names)}
    rig_plan = rig_full.scaled(resolution_scale)
    rig = replace(rig_plan, cameras=[c for c in rig_plan.cameras if c.name in names])
    # the render stage renders exactly ``only`` (the measure stage needs clean first)
    vs = [v for v in variants() if only is None or v.name in only
          or (v.name == "clean" and stage != "render")]
    if not vs:
        raise ValueError(f"no variant named {only}; known: {[v.name for v in variants()]}")
    vs = [replace(v, time_offset_s=time_offsets(names, seed, 1e-3 * TIME_OFFSET_MS))
          if v.time_offset_s is not None else v for v in vs]
    vs = [replace(v, sensor=replace(v.sensor, pixel_pitch_um=v.sensor.pixel_pitch_um
                                    / resolution_scale)) for v in vs]  # fmt: skip
    rows: list[dict[str, Any]] = []
    tmp_ctx = tempfile.TemporaryDirectory(prefix="cdpr_realism_") if work_dir is None else None
    work = Path(tmp_ctx.name) if tmp_ctx is not None else Path(str(work_dir))
    t_render = 0.0
    try:
        if stage in ("all", "render"):
            cal_plans = calibration_plan(robot, rig_plan, targets, site, calibration_frames,
                                         seed)  # fmt: skip
            seq_plans = sequence_plan(robot, sequence_frames)
            for kind, plans in (("calibration", cal_plans), ("sequence", seq_plans)):
                _write_sets(kind, rig, targets, site, robot, plans, vs,
                            {v.name: work / v.name / kind for v in vs}, seed, cam_index,
                            progress)  # fmt: skip
            t_render = time.perf_counter() - t0
        if stage == "render":
            return {"work": str(work), "render_s": round(t_render, 1),
                    "variants": [v.name for v in vs]}  # fmt: skip
        bar = progress_bar(total=len(vs), desc="calibrate + perceive", unit="variant",
                           enabled=progress)  # fmt: skip
        for v in vs:
            t1 = time.perf_counter()
            d = work / v.name
            row: dict[str, Any] = {"variant": v.name, "what": v.what}
            try:
                row.update(_calibrate(d / "calibration", d / "rig.yaml", d / "cache"))
                row.update(_perceive(d / "sequence", d / "rig.yaml"))
            except Exception as exc:  # a failed variant is a row with its message
                row["error"] = f"{type(exc).__name__}: {str(exc)[:300]}"
            row["seconds"] = round(time.perf_counter() - t1, 1)
            rows.append(row)
            bar.update(1)
        bar.close()
    finally:
        if tmp_ctx is not None:
            tmp_ctx.cleanup()
    ref = rows[0]
    for row in rows:
        for k in RATIO_KEYS:
            a, b = row.get(k), ref.get(k)
            row[f"{k}_ratio"] = (float(a) / float(b)) if a is not None and b else None
    return {"resolution_scale": resolution_scale, "calibration_frames": calibration_frames,
            "sequence_frames": sequence_frames, "seed": seed,
            "cameras": names, "render_s": round(t_render, 1),
            "runtime_s": round(time.perf_counter() - t0, 1),
            "rows": rows}  # fmt: skip


def markdown_table(res: dict[str, Any]) -> str:
    """The cost table in markdown (value and ratio to the first row)."""
    cols = [("rot_err_deg_median", "cam rot (deg)", "{:.4f}"),
            ("centre_err_mm_median", "cam centre (mm)", "{:.2f}"),
            ("rms_px_median", "RMS resid (px)", "{:.3f}"),
            ("pose_trans_err_mm_mean", "pose (mm)", "{:.2f}"),
            ("pose_rot_err_deg_mean", "pose (deg)", "{:.4f}"),
            ("tangent_err_deg_mean", "tangent (deg)", "{:.4f}")]  # fmt: skip
    head = "| variant | what | " + " | ".join(c[1] for c in cols) + " |"
    lines = [head, "|" + "---|" * (len(cols) + 2)]
    for r in res["rows"]:
        cells = []
        for k, _, fmt in cols:
            v, q = r.get(k), r.get(f"{k}_ratio")
            if v is None:
                cells.append(r.get("error", "-")[:40] if k == cols[0][0] else "-")
            else:
                cells.append(fmt.format(v) + (f" (×{q:.2f})" if q is not None else ""))
        lines.append(f"| {r['variant']} | {r['what']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_ratios(res: dict[str, Any], path: Path) -> Path:
    """Bar chart (PNG) of every variant's figures as ratios to ``clean`` (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cdpr_core.atomic_io import atomic_path

    labels = {"rot_err_deg_median": "camera rotation", "centre_err_mm_median": "camera centre",
              "rms_px_median": "RMS residual", "pose_trans_err_mm_mean": "pose translation",
              "pose_rot_err_deg_mean": "pose rotation",
              "tangent_err_deg_mean": "tangent"}  # fmt: skip
    rows = [r for r in res["rows"][1:] if r.get("rms_px_median_ratio") is not None]
    fig, ax = plt.subplots(figsize=(8.0, 4.2))
    width = 0.8 / len(RATIO_KEYS)
    for j, k in enumerate(RATIO_KEYS):
        vals = [float(r.get(f"{k}_ratio") or np.nan) for r in rows]
        ax.bar(np.arange(len(rows)) + (j - (len(RATIO_KEYS) - 1) / 2) * width, vals, width,
               label=labels[k])  # fmt: skip
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_yscale("log")
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([r["variant"] for r in rows], rotation=15, fontsize=8)
    ax.set_ylabel(f"ratio to {res['rows'][0]['variant']}")
    ax.set_title("what each imperfection costs (ratio to clean; 1 = no cost)", fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path
