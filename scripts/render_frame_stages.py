"""Where one sequence frame's rendering time goes, per stage and camera, as one JSON object.

    PYTHONPATH=... python scripts/render_frame_stages.py [--resolution-scale 1] [--frame 40]
        [--cameras cam00,cam04] [--render-cache DIR]

A frame of the paper's task (``cdpr dataset make --kind sequence``'s poses, nominal noise)
rendered by each camera as ``CameraRenderer.render`` does it, stage by stage (thread CPU,
OpenCV on one thread): the static layer copied, the moving tiles' rays cast (the platform
box, ``supersample**2`` rays per pixel), the cables, the sensor model (PSF and sigma in the
changed tiles, noise and quantisation of the frame) and the PNG encoding with the sets'
settings (``dataset_io.PNG_PARAMS``) beside OpenCV's zlib level 1; the staged image is
checked equal to ``render``'s. Also: the closed loop's adaptive supersampling of the box
on the same tiles (its time and how many radiance values differ from the full render's).
The renderer's set-up comes from the disk cache (``--render-cache``, default the user's).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cdpr_datasets.adaptive_box import draw_box_adaptive  # noqa: E402
from cdpr_datasets.cable_raster import draw_cables  # noqa: E402
from cdpr_datasets.dataset_io import encode_png  # noqa: E402
from cdpr_datasets.make_sets import frame_state, paper_task_poses  # noqa: E402
from cdpr_datasets.render import NOISE_PRESETS, CameraRenderer  # noqa: E402
from cdpr_datasets.render_cache import resolve_cache_dir  # noqa: E402
from cdpr_datasets.scene import FrameState, build_static_scene  # noqa: E402
from cdpr_datasets.site_presets import load_site_preset  # noqa: E402
from cdpr_servo.robot import load_robot  # noqa: E402


def stages(r: CameraRenderer, state: FrameState, seed: list[int]) -> dict[str, float]:
    """Thread CPU of each stage of one image of ``r`` (s), and sizes (MB)."""
    tt = time.thread_time
    t: dict[str, float] = {}
    c0 = tt()
    ref = r.render(state, np.random.default_rng(seed))
    t["render"] = tt() - c0
    c0 = tt()
    rad, depth = r.static_rad.copy(), r.static_depth.copy()
    t["static_copy"] = tt() - c0
    c0 = tt()
    dyn, boxes, dirty = r._dynamic(state)
    tl = np.flatnonzero(dirty.ravel())
    if len(tl):
        rr, dd, u, v = r._render_tiles(tl, [*r._static_quads, *dyn], r.sensor.supersample,
                                       boxes=boxes)
        rad[v, u], depth[v, u] = rr, dd
    t["ray_cast_moving"] = tt() - c0
    touched = dirty.copy()
    c0 = tt()
    if state.cables:
        draw_cables(r.cable_view, rad, depth, state.cables, 0.5 * state.cable_diameter_m,
                    touched, None)
    t["cables"] = tt() - c0
    c0 = tt()
    img = r._sensor_incremental(rad, touched, np.random.default_rng(seed))
    t["sensor_model"] = tt() - c0
    if not np.array_equal(img, ref):
        raise RuntimeError(f"{r.cam.name}: the staged image differs from render()'s")
    c0 = tt()
    png = encode_png(img)
    t["png"] = tt() - c0
    c0 = tt()
    ok, old = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    t["png_zlib1"] = tt() - c0
    t["png_mb"], t["png_zlib1_mb"] = len(png) / 1e6, len(old) / 1e6
    rad2 = r.static_rad.copy()
    c0 = tt()
    if len(tl) and not dyn:
        draw_box_adaptive(r, tl, r._static_quads, boxes, rad2, r.static_depth.copy(), None)
    t["ray_cast_moving_adaptive"] = tt() - c0
    full = r.static_rad.copy()
    if len(tl):
        full[v, u] = rr
    t["adaptive_radiance_values_differ"] = float(np.count_nonzero(rad2 != full))
    t["moving_tiles"] = float(len(tl))
    return t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution-scale", type=float, default=1.0)
    ap.add_argument("--frame", type=int, default=40, help="frame of the 150-frame task")
    ap.add_argument("--cameras", default=None, help="comma-separated subset (default all)")
    ap.add_argument("--render-cache", type=Path, default=None,
                    help="set-up cache folder (default: the user's)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    robot = load_robot("cogiro")
    rig, targets, site = load_site_preset("cogiro-12")
    if args.resolution_scale != 1.0:
        rig = rig.scaled(args.resolution_scale)
    scene = build_static_scene(site, targets)
    state = frame_state(robot, paper_task_poses(robot, 150)[args.frame], [])
    names = args.cameras.split(",") if args.cameras else rig.names
    cache = resolve_cache_dir(args.render_cache)
    out: dict[str, dict[str, float | str]] = {}
    for k, name in enumerate(rig.names):
        if name not in names:
            continue
        c0 = time.thread_time()
        r = CameraRenderer(rig[name], scene, NOISE_PRESETS["nominal"], cache_dir=cache)
        setup = time.thread_time() - c0
        r.render(state, np.random.default_rng(0))  # warm: compiled kernels, work arrays
        row: dict[str, float | str] = {"role": rig[name].role, "setup_s": setup,
                                       "setup_from_cache": float(r.cache_hit)}
        row.update(stages(r, state, [0, args.frame, k]))
        out[name] = {key: round(v, 4) if isinstance(v, float) else v for key, v in row.items()}
    print(json.dumps({"resolution_scale": args.resolution_scale, "frame": args.frame,
                      "note": "thread CPU (s) per image, OpenCV on one thread",
                      "cameras": out}))


if __name__ == "__main__":
    main()
