"""End-to-end calibration of small rendered sets, the CLI, and bad input."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from cdpr_calib.ba_problem import rotation_translation_error
from cdpr_calib.camera_model import CameraModel
from cdpr_calib.pipeline import CalibrationError, calibrate_set, run_calibration
from cdpr_calib.rig_io import Rig, load_rig, save_rig
from cdpr_cli.main import main
from tests.shared_sets import shared_set

from .calib_images import make_image_set


@pytest.fixture(scope="module")
def image_set(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    return shared_set(tmp_path_factory, make_image_set, n_cams=3, n_frames=12, seed=0)


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Detection cache shared by the tests (copied images hash the same: detected once)."""
    return tmp_path_factory.mktemp("detcache")


def tree_hash(root: Path) -> str:
    h = hashlib.sha1()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def copy_set(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_calibrate_set_end_to_end_with_report_and_cache(image_set, tmp_path, shared_cache) -> None:
    root, truth = image_set
    before = tree_hash(root)
    out = tmp_path / "rig.yaml"
    rep = tmp_path / "report"
    summary = calibrate_set(
        root, root / "targets.yaml", out, report_dir=rep, jobs=2, cache_dir=shared_cache
    )
    assert tree_hash(root) == before  # inputs untouched
    rig = load_rig(out)
    assert rig.names == ["cam00", "cam01", "cam02"]
    for m in truth["models"]:
        est = rig[m.name]
        rot, tr = rotation_translation_error(est.T_base_cam, m.T_base_cam)
        assert np.degrees(rot) < 1.0 and tr < 0.03, (m.name, np.degrees(rot), tr)
        assert abs(est.K[0, 0] / m.K[0, 0] - 1) < 0.01
        assert est.cov_T_base_cam is not None and np.all(np.linalg.eigvalsh(est.cov_T_base_cam) > 0)
    assert summary["trustworthy"] and summary["sigma_px"] < 0.5
    assert set(summary["cameras"]["cam00"]) >= {
        "frames",
        "corners",
        "rms_px",
        "rot_sigma_deg",
        "trans_sigma_mm",
    }
    for name in ("index.html", "cam_cam00.png", "camera_graph.png", "rig3d.png"):
        assert (rep / name).is_file()
    # a rerun reads every detection from the cache
    again = run_calibration(root, root / "targets.yaml", cache_dir=shared_cache)
    assert all(d.cached for d in again.detections)
    # (GTSAM elimination is multithreaded: equal up to rounding)
    assert again.summary["sigma_px"] == pytest.approx(summary["sigma_px"], rel=1e-6)
    # the same optimum from an initial rig perturbed by 5 deg / 0.3 m and 5 % focal
    rng = np.random.default_rng(4)
    for cam in rig.cameras:
        R = Rotation.from_rotvec(
            np.radians(5) * Rotation.random(random_state=rng).as_rotvec() / np.pi
        ).as_matrix()
        cam.T_base_cam[:3, :3] = R @ cam.T_base_cam[:3, :3]
        cam.T_base_cam[:3, 3] += 0.3 * rng.normal(size=3) / np.sqrt(3)
        cam.K[:2, :2] *= 1.05
    init = tmp_path / "init_rig.yaml"
    save_rig(rig, init)
    pert = run_calibration(root, root / "targets.yaml", cache_dir=shared_cache, init=init)
    for c in again.cameras:
        r, t = rotation_translation_error(pert.result.T_base_cam[c], again.result.T_base_cam[c])
        assert np.degrees(r) < 1e-5 and t < 1e-6
        assert pert.result.intrinsics[c][0] == pytest.approx(
            again.result.intrinsics[c][0], rel=1e-7
        )


def test_cli_calibrate_json_and_out_replaced_only_on_success(image_set, tmp_path, capsys) -> None:
    root, truth = image_set
    roles = Rig(
        [
            CameraModel(
                m.name,
                "stereo",
                {"index": 0, "side": s},
                "opencv",
                m.resolution,
                np.eye(3),
                np.zeros(5),
                np.eye(4),
            )
            for m, s in zip(truth["models"][1:], ("left", "right"), strict=True)
        ]
    )
    save_rig(roles, tmp_path / "roles.yaml")
    out = tmp_path / "rig.yaml"
    out.write_text("sentinel")
    bad_targets = tmp_path / "targets.yaml"
    t = yaml.safe_load((root / "targets.yaml").read_text())
    for b in t["boards"]:
        b["dictionary"] = "DICT_6X6_1000"
    bad_targets.write_text(yaml.safe_dump(t))
    # targets file that does not match the boards in the images
    rc = main(["calibrate", str(root), "--targets", str(bad_targets), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "no board of" in err and "Traceback" not in err
    # the message also says how large a marker must be in these images
    assert "px images a marker under" in err and "min_marker_perimeter_rate 0.03" in err
    assert out.read_text() == "sentinel"
    rc = main(
        [
            "calibrate",
            str(root),
            "--targets",
            str(root / "targets.yaml"),
            "--out",
            str(out),
            "--json",
            "--jobs",
            "1",
            "--roles",
            str(tmp_path / "roles.yaml"),
        ]
    )
    captured = capsys.readouterr()
    assert rc == 0
    summary = json.loads(captured.out)
    assert summary["out_rig"] == str(out)
    rig = load_rig(out)
    assert rig.names == ["cam00", "cam01", "cam02"]
    assert rig["cam00"].role == "pose" and rig["cam02"].pair == {"index": 0, "side": "right"}
    assert rig["cam01"].K[0, 0] > 100  # only the roles were copied


def test_cli_corners_subpix_turns_the_saddle_refinement_off(image_set, tmp_path, capsys) -> None:
    """``--corners subpix`` detects with cornerSubPix only (its own cache entries), and on
    these rendered images the default saddle refinement fits the corners more tightly."""
    root, _ = image_set
    sigma = {}
    for mode in ("subpix", "saddle"):
        rc = main(["calibrate", str(root), "--targets", str(root / "targets.yaml"), "--out",
                   str(tmp_path / f"rig_{mode}.yaml"), "--json", "--corners", mode])  # fmt: skip
        captured = capsys.readouterr()
        assert rc == 0, captured.err
        sigma[mode] = json.loads(captured.out)["sigma_px"]
    assert sigma["saddle"] < 0.9 * sigma["subpix"], sigma
    with pytest.raises(SystemExit) as exc:  # argparse's usage error
        main(["calibrate", str(root), "--targets", str(root / "targets.yaml"), "--out",
              str(tmp_path / "rig.yaml"), "--corners", "harris"])  # fmt: skip
    assert exc.value.code == 2 and "--corners" in capsys.readouterr().err


def test_corrupt_wrong_size_and_missing_images_are_reported_not_fatal(
    image_set, tmp_path, shared_cache
) -> None:
    root = copy_set(image_set[0], tmp_path / "set")
    (root / "cam01" / "data" / "000003.png").write_bytes(b"not a png at all")
    cv2.imwrite(str(root / "cam02" / "data" / "000004.png"), np.zeros((100, 120), np.uint8))
    (root / "cam00" / "data" / "000005.png").unlink()  # listed in data.csv, file missing
    # missing frames for a camera: drop two rows of its data.csv
    csv = root / "cam00" / "data.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines[:2] + lines[4:]) + "\n")
    before = tree_hash(root)
    out = run_calibration(root, root / "targets.yaml", cache_dir=shared_cache)
    assert tree_hash(root) == before
    w = "\n".join(out.warnings)
    assert "cam01/data/000003.png" in w and "cannot decode" in w
    assert "cam02/data/000004.png" in w and "120x100" in w
    assert "cam00/data/000005.png" in w and "cannot read" in w
    assert out.summary["cameras"]["cam00"]["frames"] <= 9


def test_too_few_views_names_the_camera(image_set, tmp_path, shared_cache) -> None:
    root = copy_set(image_set[0], tmp_path / "set")
    csv = root / "cam02" / "data.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines[:3]) + "\n")  # two frames left
    with pytest.raises(CalibrationError, match="cam02") as exc:
        calibrate_set(root, root / "targets.yaml", tmp_path / "rig.yaml", cache_dir=shared_cache)
    assert "views" in str(exc.value) or "frames" in str(exc.value)
    assert not (tmp_path / "rig.yaml").exists()


def test_targets_without_fixed_board_calibrate_in_relative_mode_bad_init_is_an_error(
    image_set, tmp_path, shared_cache
) -> None:
    root, truth = image_set
    t = yaml.safe_load((root / "targets.yaml").read_text())
    t["fixed"] = []
    p = tmp_path / "targets.yaml"
    p.write_text(yaml.safe_dump(t))
    summary = calibrate_set(root, p, tmp_path / "rig.yaml", cache_dir=shared_cache)
    ref = summary["gauge"]["reference_camera"]
    assert summary["gauge"]["mode"] == "relative" and ref in ("cam00", "cam01", "cam02")
    assert any("relative mode" in w and ref in w for w in summary["warnings"])
    rig = load_rig(tmp_path / "rig.yaml")
    assert rig.metadata["frame"].startswith(f"camera {ref}")
    T_true = {m.name: m.T_base_cam for m in truth["models"]}
    for m in truth["models"]:  # the truth expressed in the reference camera's frame
        rot, tr = rotation_translation_error(rig[m.name].T_base_cam,
                                             np.linalg.inv(T_true[ref]) @ T_true[m.name])
        assert np.degrees(rot) < 1.0 and tr < 0.03, (m.name, np.degrees(rot), tr)
    assert np.allclose(rig[ref].T_base_cam, np.eye(4), atol=1e-6)
    with pytest.raises(CalibrationError, match="--reference-camera camX is not a camera.*cam00"):
        calibrate_set(root, p, tmp_path / "rig2.yaml", cache_dir=shared_cache,
                      reference_camera="camX")
    bad = tmp_path / "init.yaml"
    bad.write_text("cam0: {camera_model: pinhole}\n")
    with pytest.raises(CalibrationError, match="intrinsics"):
        calibrate_set(
            root, root / "targets.yaml", tmp_path / "rig.yaml", init=bad, cache_dir=shared_cache
        )


def test_opencv_peer_per_camera_group_on_rendered_images(image_set, shared_cache) -> None:
    """Where calibrateMultiview cannot take the whole rig, it runs on each group of cameras
    linked by shared complete wand views; on these rendered images our poses relative to the
    group's reference camera beat it."""
    from cdpr_calib.bench import complete_view_groups, opencv_groups
    from cdpr_calib.projection import K_dist_to_intrinsics

    root, truth = image_set
    out = run_calibration(root, root / "targets.yaml", cache_dir=shared_cache)
    T_true = {m.name: m.T_base_cam for m in truth["models"]}
    intr_true = {m.name: K_dist_to_intrinsics(m.K, m.dist) for m in truth["models"]}
    board, groups, views = complete_view_groups(out)
    assert groups and all(len(g) >= 2 for g in groups)
    for g in groups:  # every camera of a group shares >= 3 complete views with another one
        for a in g:
            assert any(len(views[a] & views[b]) >= 3 for b in g if b != a)
    rep = opencv_groups(out, out.result.T_base_cam, out.result.intrinsics, T_true, intr_true)
    assert "error" not in rep, rep
    assert rep["board"] == board
    assert len(rep["cameras"]) == sum(len(g) - 1 for g in groups)
    for row in rep["cameras"].values():
        assert np.isfinite(row["opencv_rel_rot_err_deg"])
    assert rep["ours_rel_rot_err_deg_median"] < rep["opencv_rel_rot_err_deg_median"]
    assert rep["ours_rel_trans_err_mm_median"] < rep["opencv_rel_trans_err_mm_median"]
    none = opencv_groups(out, out.result.T_base_cam, out.result.intrinsics, T_true, intr_true,
                         min_views=10_000)
    assert "error" in none


def test_opencv_peer_whole_rig_links_cameras_the_carried_board_does_not() -> None:
    """calibrateMultiview on the whole cogiro-12 rig (projection-only view plan of the
    calibration sets): the carried board's shared views alone leave the cameras in separate
    groups; with the platform and fixed-board frames every camera gets a pose in the base
    frame, with finite errors, and our bundle adjustment on the same detections is at least
    as accurate on the median extrinsic errors."""
    from dataclasses import replace

    from scipy.sparse.csgraph import connected_components

    from cdpr_calib.bench import camera_errors, opencv_whole_rig, summarise, whole_rig_frames
    from cdpr_calib.observations import (
        TargetLayout,
        merge_static_detections,
        merge_still_platform,
    )
    from cdpr_calib.rig_io import load_rig
    from cdpr_datasets.site_presets import preset_dir

    from .calib_synth import cogiro_plan_scene
    from .test_calib_cogiro_sim import calibrate

    s = cogiro_plan_scene(n_frames=40, resolution_scale=1.0)
    dets = merge_still_platform(merge_static_detections(s.detections, s.layout), s.layout)
    res = {c.name: c.resolution for c in load_rig(preset_dir() / "rig.yaml").cameras}
    fr = whole_rig_frames(s.cameras, dets, s.layout)
    assert fr.count("carried") and fr.count("platform") and fr.count("base")
    # no frame holds a corner that one of its cameras does not see
    for fi in range(len(fr.kinds)):
        seen = fr.img[fr.mask[:, fi] == 1, fi, :, 0]
        assert (seen >= 0).all()
    carried = fr.mask[:, [i for i, k in enumerate(fr.kinds) if k == "carried"]].astype(int)
    n_groups, _ = connected_components(carried @ carried.T > 0, directed=False)
    assert n_groups > 1  # the carried board alone does not link the rig

    pr = opencv_whole_rig(s.cameras, res, dets, s.layout)
    assert "error" not in pr, pr
    assert set(pr["T_base_cam"]) == set(s.cameras)
    assert pr["frames"]["base"]["kept"] >= 1
    peer = summarise(camera_errors(pr["T_base_cam"], pr["intrinsics"], s.T_base_cam, s.intrinsics))
    assert all(np.isfinite(v) for v in peer.values())
    ba = calibrate(replace(s, detections=dets))
    ours = summarise(camera_errors(ba.T_base_cam, ba.intrinsics, s.T_base_cam, s.intrinsics))
    assert ours["rot_err_deg_median"] <= peer["rot_err_deg_median"]
    assert ours["trans_err_mm_median"] <= peer["trans_err_mm_median"]

    no_fixed = TargetLayout(s.layout.board_points, {}, s.layout.platform)
    assert "fixed board" in opencv_whole_rig(s.cameras, res, dets, no_fixed)["error"]


def test_surveyed_board_sigma_and_cli_reference_camera(image_set, tmp_path, shared_cache,
                                                       capsys) -> None:  # fmt: skip
    """A fixed board surveyed with 0.5 mm per corner: its pose a BA variable, the cameras in
    the base frame with a covariance that includes the survey; ``--reference-camera``."""
    root, truth = image_set
    t = yaml.safe_load((root / "targets.yaml").read_text())
    for f in t["fixed"]:
        f["survey_sigma_mm"] = 0.5
    p = tmp_path / "targets.yaml"
    p.write_text(yaml.safe_dump(t))
    exact = run_calibration(root, root / "targets.yaml", cache_dir=shared_cache)
    surv = run_calibration(root, p, cache_dir=shared_cache)
    assert exact.summary["gauge"]["mode"] == "fixed"
    assert surv.summary["gauge"]["mode"] == "surveyed"
    assert surv.rig.metadata["frame"].startswith("base (surveyed boards")
    grow = []
    for m in truth["models"]:
        rot, tr = rotation_translation_error(surv.rig[m.name].T_base_cam, m.T_base_cam)
        assert np.degrees(rot) < 1.0 and tr < 0.03, (m.name, np.degrees(rot), tr)
        s_ex = exact.summary["cameras"][m.name]["trans_sigma_mm"]
        s_sv = surv.summary["cameras"][m.name]["trans_sigma_mm"]
        assert s_sv >= 0.99 * s_ex
        grow.append(s_sv / s_ex)
    assert max(grow) > 1.05, grow  # the survey's uncertainty shows in the covariance
    # the benchmark's re-runs (from the truth, from a perturbed start) keep the survey prior:
    # without it their problem had no gauge ("no camera sees a fixed surveyed board")
    from cdpr_calib.bench import bench_calib

    b = bench_calib(root, targets=p, peer=False, cache_dir=shared_cache)
    assert b["ba_from_truth"]["same_optimum_rot_diff_deg_max"] < 1e-3
    assert b["ba_from_truth"]["same_optimum_trans_diff_mm_max"] < 0.05
    assert b["ours"]["rot_err_deg_max"] < 1.0
    assert b["perturbed"]["rot_diff_deg_max"] < 0.01
    out = tmp_path / "rig.yaml"
    rc = main(["calibrate", str(root), "--targets", str(root / "targets.yaml"), "--out",
               str(out), "--reference-camera", "cam01", "--json"])  # fmt: skip
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["gauge"]["reference_camera"] == "cam01"
    assert np.allclose(load_rig(out)["cam01"].T_base_cam, np.eye(4), atol=1e-6)
