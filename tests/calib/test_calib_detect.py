"""ChArUco detection: accuracy against the projected truth, cache, parallel = serial."""

from __future__ import annotations

import json

import numpy as np

from cdpr_calib.detect import DetectorParams, detect_images
from cdpr_datasets.dataset_io import DatasetReader
from tests.shared_sets import shared_set

from .calib_images import make_image_set


def _corner_errors_px(dets, reader, truth) -> np.ndarray:
    """Distances (px) of every detected corner to the projection of its true position."""
    models = {m.name: m for m in truth["models"]}
    errs = []
    for d in dets:
        for board, (ids, px) in d.boards.items():
            T = (reader.targets().fixed[0].T_base_board if board == "fixed0"
                 else truth["wand"][d.frame_id])
            p = truth["points"][board][ids] @ T[:3, :3].T + T[:3, 3]
            errs.append(np.linalg.norm(models[d.camera].project(p) - px, axis=1))
    return np.concatenate(errs)

def test_detection_accuracy_cache_and_parallel(tmp_path, tmp_path_factory) -> None:
    root, truth = shared_set(tmp_path_factory, make_image_set, n_cams=2, n_frames=3, seed=3)
    r = DatasetReader(root)
    images = [(c, f, r.entry(c, f).path) for c in r.cameras for f in r.camera_frames(c)]
    cache = tmp_path / "cache"
    serial = detect_images(images, r.targets(), cache_dir=cache, jobs=1)
    for d in serial:
        assert d.error is None and not d.cached
    e = _corner_errors_px(serial, r, truth)
    assert len(e) > 100 and np.median(e) < 0.2
    files = list(cache.glob("*.json"))
    assert len(files) == len(images)
    json.loads(files[0].read_text())  # data, not pickle
    again = detect_images(images, r.targets(), cache_dir=cache, jobs=2)
    assert all(d.cached for d in again)
    for a, b in zip(serial, again, strict=True):
        assert a.boards.keys() == b.boards.keys()
        for k in a.boards:
            assert np.array_equal(a.boards[k][0], b.boards[k][0])
            assert np.array_equal(a.boards[k][1], b.boards[k][1])
    # other detector parameters: detected again (parallel), same result
    other = detect_images(images, r.targets(), DetectorParams(min_corners=5), cache, jobs=2)
    assert not any(d.cached for d in other)
    for a, b in zip(serial, other, strict=True):
        for k in b.boards:
            assert np.allclose(a.boards[k][1], b.boards[k][1])
    # markers identified against the whole 1000-marker dictionaries: the same corners
    full = detect_images(images, r.targets(), DetectorParams(used_ids_only=False))
    for a, b in zip(serial, full, strict=True):
        assert a.boards.keys() == b.boards.keys()
        for k in a.boards:
            assert np.array_equal(a.boards[k][0], b.boards[k][0])
            assert np.array_equal(a.boards[k][1], b.boards[k][1])


def test_saddle_refinement_is_more_accurate_and_keyed(tmp_path) -> None:
    """The point-symmetry refinement (default) against cornerSubPix alone, same images: closer
    to the projected truth; the two settings have different cache keys."""
    from cdpr_calib.detect import params_key

    root = tmp_path / "set"
    truth = make_image_set(root, n_cams=2, n_frames=2, seed=5)
    r = DatasetReader(root)
    images = [(c, f, r.entry(c, f).path) for c in r.cameras for f in r.camera_frames(c)]
    assert params_key(DetectorParams(), r.targets()) != params_key(
        DetectorParams(saddle_refine=False), r.targets()
    )
    med = {}
    for refine in (True, False):
        dets = detect_images(images, r.targets(), DetectorParams(saddle_refine=refine))
        e = _corner_errors_px(dets, r, truth)
        assert len(e) > 50
        med[refine] = float(np.median(e))
    assert med[True] < 0.8 * med[False], med


def test_saddle_radius_rules() -> None:
    """The disc stays inside the symmetric part around a saddle: the white margin (+1 px,
    at most a quarter of the spacing), or the margin and the markers' black border."""
    from cdpr_calib.saddle_refine import saddle_radius
    from cdpr_calib.targets import BoardSpec

    spec = BoardSpec("w", "charuco", (6, 5), 0.2, 0.15, "DICT_5X5_1000")  # margin 1/8 square
    assert saddle_radius(40.0, spec, rule="margin") == 6  # 5 px margin + 1
    assert saddle_radius(200.0, spec, rule="margin") == 8  # capped
    # border: 0.15 / 7 / 0.2 = 0.107 of the spacing -> (0.125 + 0.107) * 40 - 0.5 = 8.8
    assert saddle_radius(40.0, spec, hi=12, rule="border") == 8
    assert saddle_radius(8.0, spec, rule="border") == 2
