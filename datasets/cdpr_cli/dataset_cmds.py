"""``cdpr dataset make``, ``cdpr bench render`` and ``cdpr bench dataset``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from cdpr_cli.main import add_jobs_option
from cdpr_core.progress import progress_bar


def _error(msg: str) -> Exception:
    from cdpr_cli.main import CliError

    return CliError(msg)


def _print(obj: Any, as_json: bool) -> None:
    if as_json:
        print(json.dumps(obj))
    else:
        for key, val in obj.items():
            print(f"{key}: {val}")


def add_render_cache_args(g: Any) -> None:
    """``--render-cache DIR`` and ``--no-render-cache`` (the renderer's set-up on disk)."""
    g.add_argument("--render-cache", type=Path, default=None, metavar="DIR",
                   help="folder of the renderer's set-up cache (ray maps, static layers) "
                        "(default $CDPR_RENDER_CACHE, else $XDG_CACHE_HOME/cdpr-vision/render)")
    g.add_argument("--no-render-cache", action="store_true",
                   help="build the renderer's set-up without the disk cache (default: cached)")


def render_cache_dir(args: argparse.Namespace) -> Path | None:
    """The cache folder the options of :func:`add_render_cache_args` name (None: off)."""
    from cdpr_datasets.render_cache import resolve_cache_dir

    return resolve_cache_dir(getattr(args, "render_cache", None),
                             disabled=getattr(args, "no_render_cache", False))


# ---- dataset make ------------------------------------------------------------------------
def _read_poses(path: Path) -> list[Any]:
    """Poses from a CSV ``x,y,z,qw,qx,qy,qz`` (T_base_platform, header optional)."""
    import numpy as np

    from cdpr_calib.image_set import row_to_pose

    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise _error(f"cannot read poses file {path}: {exc}") from None
    poses = []
    for i, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith(("#", "x")):
            continue
        try:
            vals = [float(v) for v in line.split(",")]
            if len(vals) != 7 or not np.all(np.isfinite(vals)):
                raise ValueError
            poses.append(row_to_pose(vals))
        except ValueError:
            raise _error(f"{path} line {i}: expected 7 numbers x,y,z,qw,qx,qy,qz") from None
    if not poses:
        raise _error(f"{path}: no poses")
    return poses


def _time_offsets(items: list[str] | None) -> dict[str, float] | None:
    """``CAM=MS`` items of ``--camera-time-offset-ms`` as seconds per camera."""
    if not items:
        return None
    out = {}
    for it in items:
        cam, sep, ms = it.partition("=")
        try:
            if not sep or not cam:
                raise ValueError
            out[cam] = 1e-3 * float(ms)
        except ValueError:
            raise _error(f"--camera-time-offset-ms: expected CAM=MS (e.g. cam03=4.5), got "
                         f"'{it}'") from None
    return out


def _make(args: argparse.Namespace) -> int:
    from cdpr_datasets.dataset_io import DatasetError
    from cdpr_datasets.make_sets import SetSpec, make_set

    spec = SetSpec(
        preset=args.preset,
        kind=args.kind,
        seed=args.seed,
        frames=args.frames,
        resolution_scale=args.resolution_scale,
        noise=args.noise,
        supersample=args.supersample,
        cameras=args.cameras.split(",") if args.cameras else None,
        survey_plates=args.survey_plates,
        survey_sigma_mm=args.survey_sigma_mm,
        survey_plate_m=args.survey_plate_m,
        wand_fps=args.wand_fps,
        camera_time_offset_s=_time_offsets(args.camera_time_offset_ms),
        board_scale=args.board_scale,
        trigger_jitter_s=1e-3 * args.trigger_jitter_ms,
    )
    poses = None
    if args.poses is not None:
        if args.kind != "sequence":
            raise _error("--poses is only for --kind sequence")
        poses = _read_poses(Path(args.poses))
    from cdpr_cli.execution import cli_executor

    try:
        spec.validate()
        with cli_executor(args) as ex:
            out = make_set(spec, args.out, overwrite=args.overwrite, jobs=args.jobs,
                           poses=poses, progress=not args.quiet, executor=ex,
                           render_cache=render_cache_dir(args))  # fmt: skip
    except (ValueError, DatasetError) as exc:
        raise _error(str(exc)) from None
    except OSError as exc:
        raise _error(f"cannot write the set {args.out}: {exc} (nothing was left behind)") from None
    from cdpr_calib.image_set import DatasetReader

    r = DatasetReader(out)
    _print({"set": str(out), "kind": r.kind, "frames": len(r.frames()),
            "cameras": len(r.cameras)}, args.json)  # fmt: skip
    return 0


# ---- bench render --------------------------------------------------------------------------
def _bench_render(args: argparse.Namespace) -> int:
    from cdpr_datasets.bench import bench_render
    from cdpr_datasets.render import NOISE_PRESETS
    from cdpr_datasets.sensor_model import unknown_preset_message

    if args.noise not in NOISE_PRESETS:
        raise _error(unknown_preset_message(args.noise))
    if not 0.02 <= args.resolution_scale <= 1.0 or args.frames < 1:
        raise _error("--resolution-scale must be in [0.02, 1] and --frames >= 1")
    bar = progress_bar(total=args.frames, desc="bench render", enabled=not args.quiet, leave=True)
    res = bench_render(args.resolution_scale, args.noise, args.frames, progress=bar)
    bar.close()
    _print(res, args.json)
    return 0


# ---- bench dataset -------------------------------------------------------------------------
def _bench_dataset(args: argparse.Namespace) -> int:
    from cdpr_datasets.bench import bench_corners, corners_of_set
    from cdpr_datasets.dataset_io import DatasetError
    from cdpr_datasets.render import NOISE_PRESETS
    from cdpr_datasets.sensor_model import unknown_preset_message

    if args.set is not None:
        try:
            r = corners_of_set(args.set)
        except DatasetError as exc:
            raise _error(str(exc)) from None
        _print(r, args.json)
        return 0
    noises = args.noise.split(",")
    bad = [n for n in noises if n not in NOISE_PRESETS]
    if bad:
        raise _error("; ".join(unknown_preset_message(n) for n in bad))
    bar = progress_bar(
        total=args.frames * len(noises), desc="bench dataset", enabled=not args.quiet, leave=True
    )
    res = bench_corners(noises, args.frames, args.resolution_scale, args.seed, progress=bar)
    bar.close()
    if not args.json:
        for n in noises:
            print(f"{n}: median {res[n]['median_px']} px, p95 {res[n]['p95_px']} px, "
                  f"{res[n]['corners']} corners")  # fmt: skip
        return 0
    _print(res, True)
    return 0


def register(commands: Any, bench: Any) -> None:
    """Register ``dataset make`` and ``bench render|dataset``."""
    from cdpr_cli.execution import add_executor_args

    ds = commands.add_parser("dataset", help="synthetic image sets of the CoGiRo site")
    sub = ds.add_subparsers(dest="dataset_command", required=True, metavar="ACTION")
    mk = sub.add_parser("make", help="render a calibration set or a sequence with ground truth")
    mk.add_argument("--preset", default="cogiro", help="site preset (cogiro)")
    mk.add_argument("--kind", choices=["calibration", "sequence"], default="calibration",
                    help="a calibration set (boards) or a sequence of the paper's task")
    mk.add_argument("--seed", type=int, default=0, help="seed of the poses and the noise")
    mk.add_argument(
        "--frames",
        type=int,
        default=None,
        help="frames (default: 300 calibration, 150 sequence = 15 s at 10 Hz)",
    )
    mk.add_argument(
        "--resolution-scale",
        type=float,
        default=1.0,
        help="scale of every camera's resolution (small sets for tests)",
    )
    mk.add_argument("--noise", default="nominal",
                    help="clean | ideal (sensor noise only) | nominal (a site that errs like a "
                         "real one: defocus, illumination, JPEG, surveyed boards, bowed board) "
                         "| harsh")
    mk.add_argument("--supersample", type=int, default=None, help="rays per pixel per axis")
    mk.add_argument("--cameras", default=None, help="comma-separated subset (default: all 12)")
    mk.add_argument("--survey-plates", type=int, default=0, metavar="N",
                    help="survey marker plates on the floor and walls; writes survey.yaml "
                         "(centres perturbed by --survey-sigma-mm) and survey_truth.yaml")
    mk.add_argument("--survey-sigma-mm", type=float, default=0.5,
                    help="survey 1-sigma per axis of the plates' centres [mm]")
    mk.add_argument("--survey-plate-m", type=float, default=0.4,
                    help="marker side of the survey plates [m]")
    mk.add_argument("--wand-fps", type=float, default=None,
                    help="calibration sets: the carried board moves through each view in a "
                         "burst of frames at this rate [Hz] (default: still views)")
    mk.add_argument("--camera-time-offset-ms", nargs="+", default=None, metavar="CAM=MS",
                    help="free-running cameras: CAM's image stamped t is taken at t + MS ms "
                         "(needs --wand-fps; truth in sync_truth.yaml)")
    mk.add_argument("--trigger-jitter-ms", type=float, default=0.0, metavar="MS",
                    help="each camera's capture delay in each frame is drawn from N(0, MS^2) "
                         "ms (seeded; the moving carried board with --wand-fps, the platform "
                         "in sequences; truth in sync_truth.yaml) (default: 0, no jitter)")
    mk.add_argument("--board-scale", type=float, default=1.0,
                    help="printed size of the carried board over its targets.yaml size "
                         "(e.g. 1.003: printed 0.3 %% too large)")
    mk.add_argument(
        "--poses",
        default=None,
        help="sequence poses CSV x,y,z,qw,qx,qy,qz (default: the paper's task)",
    )
    add_render_cache_args(mk)
    add_jobs_option(mk, "render workers (tasks: consecutive frames of one camera)")
    add_executor_args(mk)
    mk.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    mk.add_argument("--quiet", action="store_true", help="no progress bar")
    mk.add_argument("--json", action="store_true", help="print one JSON object")
    mk.add_argument("out", metavar="OUT", help="folder of the set to write")
    mk.set_defaults(func=_make)

    br = bench.add_parser("render", help="renderer speed: 12-camera frame set, one core")
    br.add_argument("--resolution-scale", type=float, default=1.0,
                    help="image size relative to the real cameras")
    br.add_argument("--noise", default="nominal", help="clean | ideal | nominal | harsh")
    br.add_argument("--frames", type=int, default=3, help="frame sets to render")
    br.add_argument("--quiet", action="store_true", help="no progress bar")
    br.add_argument("--json", action="store_true", help="print one JSON object")
    br.set_defaults(func=_bench_render)

    bd = bench.add_parser("dataset",
                          help="OpenCV ChArUco corner error vs truth per noise preset")  # fmt: skip
    bd.add_argument(
        "set",
        nargs="?",
        default=None,
        help="measure this calibration set instead of rendering new views",
    )
    bd.add_argument("--noise", default="clean,ideal,nominal,harsh",
                    help="comma-separated noise presets to compare")
    bd.add_argument("--frames", type=int, default=24, help="frame sets per noise preset")
    bd.add_argument("--resolution-scale", type=float, default=0.5,
                    help="image size relative to the real cameras")
    bd.add_argument("--seed", type=int, default=0, help="seed of the poses and the noise")
    bd.add_argument("--quiet", action="store_true", help="no progress bar")
    bd.add_argument("--json", action="store_true", help="print one JSON object")
    bd.set_defaults(func=_bench_dataset)
