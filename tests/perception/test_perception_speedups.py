"""The perception speed-ups keep the accuracy: on one small rendered sequence, in one run, the
cable tangents with the reused (equilibrium-corrected) tension distribution against those with
a distribution solved afresh at every frame, and the bench's per-stage CPU figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_perception.bench import STAGES, run_perception_bench, stage_table
from cdpr_perception.cable_prior import PerceptionPriors
from cdpr_servo.perception_cable_prior import RobotCablePrior
from cdpr_servo.robot import load_robot

from .sequence_set import write_sequence_set


@pytest.fixture(scope="module")
def seq(tmp_path_factory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("speed") / "seq"
    # 10 cm steps: every frame after the first reuses the first frame's distribution
    write_sequence_set(out, n_frames=3, seed=5, pose_scale=0.4, stereo_scale=0.3, step_m=0.1)
    return out


def _priors(seq, reuse_m: float) -> PerceptionPriors:  # type: ignore[no-untyped-def]
    robot = load_robot(seq / "robot.yaml")
    return PerceptionPriors(RobotCablePrior(robot, tension_reuse_m=reuse_m),
                            np.asarray(robot.home_T_base_platform, dtype=np.float64))


def test_reused_tensions_keep_the_tangent_and_pose_accuracy(seq) -> None:  # type: ignore[no-untyped-def]
    """Same sequence, same run: the default prior (the first frame's tension distribution
    moved to each pose's equilibrium) against one solving the distribution at every frame
    (``tension_reuse_m=0``, the prior before the change). The pose does not depend on the
    cable prior (identical errors); the tangent errors stay within 0.001 deg of the exact
    prior's, mean below 0.02 deg, and every tangent is measured in both."""
    from cdpr_datasets.dataset_io import DatasetReader

    gt = DatasetReader(seq).groundtruth_platform()
    probe = _priors(seq, 0.5).cables
    assert isinstance(probe, RobotCablePrior)
    for fid in sorted(gt):
        probe.curves(gt[fid])
    assert probe._H_cache is not None  # the set's poses all reuse the first one's solve
    np.testing.assert_array_equal(probe._H_cache[0], gt[min(gt)])
    exact = run_perception_bench(seq, priors=_priors(seq, 0.0))
    reused = run_perception_bench(seq, priors=_priors(seq, 0.5))
    for key in ("pose_trans_err_mm_mean", "pose_rot_err_deg_mean", "pose_nees_mean"):
        assert reused[key] == exact[key], key
    assert reused["tangent_detect_rate"] == exact["tangent_detect_rate"]
    assert reused["tangent_detect_rate"] > 0.7
    assert reused["tangent_err_deg_mean"] < 0.02
    assert abs(reused["tangent_err_deg_mean"] - exact["tangent_err_deg_mean"]) < 1e-3
    assert abs(reused["tangent_err_deg_p95"] - exact["tangent_err_deg_p95"]) < 2e-3


def test_bench_reports_the_cpu_of_every_stage(seq) -> None:  # type: ignore[no-untyped-def]
    """Mean and p95 CPU of each stage (the smoother included) and the frame-set rate one core
    sustains, consistent with each other; the text table lists every stage."""
    r = run_perception_bench(seq, priors=_priors(seq, 0.5))
    for name in STAGES:
        for stat in ("mean", "p95"):
            v = r[f"cpu_{name}_ms_{stat}"]
            assert v is not None and math.isfinite(v) and v >= 0, (name, stat)
    assert r["cpu_smoother_ms_mean"] > 0  # the smoother ran on every tracking frame
    assert r["cpu_pipeline_ms_mean"] >= r["latency_cpu_ms_mean"]
    assert r["cpu_frame_sets_per_s"] == pytest.approx(1e3 / r["cpu_pipeline_ms_mean"])
    table = stage_table(r)
    for name in (*STAGES, "pipeline"):
        assert name in table


def test_shared_station_projection_gives_the_same_lengths_and_ridges() -> None:
    """The frame processor projects every cable's stations once per camera and reuses them
    for both the choice of cameras and the ridges: the stations' projected lengths match
    :func:`projected_lengths_px` over the same span (to 1e-6 relative: 32 points instead of
    40 on a nearly straight curve; 0 for a cable out of view; for one partly out of view, the
    polyline of the part inside, within one station spacing), and the ridges found from the
    given stations are those found from the camera's own projection, to the bit."""
    from cdpr_perception import cable_tangent as C
    from cdpr_perception import synthetic as S

    A = np.array([-7.3, -5.3, 5.4])
    B = np.array([0.3, 0.2, 1.5])
    d = B - A
    bx = float(np.hypot(d[0], d[1]))
    curves = [C.CableCurve(A, float(np.arctan2(d[1], d[0])), float((d[2] - c * bx**2) / bx), c)
              for c in (7.5e-4, 6e-4)]
    curves.append(C.CableCurve(A + [0, 0, 50.0], curves[0].gamma, curves[0].a, curves[0].c))
    cams = S.stereo_pair_looking_at(A, B - A, resolution=(960, 720), focal_px=1050.0)
    cfg = C.TangentConfig()
    x_lo, x_hi = cfg.x_start_m, cfg.x_start_m + cfg.fit_length_m
    half_out = C.CableCurve(A, curves[0].gamma + 1.2, curves[0].a + 0.3, curves[0].c)
    for cam in cams:
        uv, depth = C.project_stations(cam, [*curves, half_out], x_lo, x_hi, cfg.n_stations)
        assert uv.shape == (4, 3 * cfg.n_stations + 1, 2)
        got = C.station_lengths_px(cam, uv, depth, cfg.n_stations)
        want = C.projected_lengths_px(cam, [*curves, half_out], x_lo, x_hi)
        assert got[2] == 0.0 and want[2] == 0.0 and got[0] > 100
        np.testing.assert_allclose(got[:2], want[:2], rtol=1e-6)
        spacing = got[0] / (cfg.n_stations - 1)
        assert 0 < got[3] < 0.5 * got[0] and abs(got[3] - want[3]) < spacing
    pts = np.concatenate([t.points(np.linspace(0, 3, 3000)) for t in curves[:2]])
    img = S.render_cable(cams[0], pts, 3.0, rng=np.random.default_rng(9))
    own = C.sparse_ridges_camera(img, cams[0], curves[:2], x_lo, x_hi, cfg.n_stations, cfg, 0.01)
    given = C.sparse_ridges_camera(img, cams[0], curves[:2], x_lo, x_hi, cfg.n_stations, cfg,
                                   0.01, stations=C.project_stations(cams[0], curves[:2], x_lo,
                                                                     x_hi, cfg.n_stations))
    for (rp, x), (rq, y) in zip(own, given, strict=True):
        assert rp.n >= 20
        np.testing.assert_array_equal(rp.uv, rq.uv)
        np.testing.assert_array_equal(x, y)


def test_joint_problem_rows_match_the_per_camera_form_and_finite_differences() -> None:
    """The joint cable problem evaluates all points at once (the cameras' rotations stacked
    per point): its residuals and Jacobian equal the per-camera ``_curve_rows`` form (to
    1e-12 relative) and its Jacobian matches central differences of its residuals."""
    from cdpr_perception import cable_fit as F
    from cdpr_perception import cable_tangent as C
    from cdpr_perception import synthetic as S
    from cdpr_perception.cameras import project_base

    A = np.array([-7.3, -5.3, 5.4])
    B = np.array([0.3, 0.2, 1.5])
    d = B - A
    bx = float(np.hypot(d[0], d[1]))
    cams = S.stereo_pair_looking_at(A, B - A, resolution=(960, 720), focal_px=1050.0)
    rng = np.random.default_rng(3)
    datas, As = [], []
    for c, dg in ((7.5e-4, 0.0), (6e-4, 0.01)):
        cur = C.CableCurve(A, float(np.arctan2(d[1], d[0])) + dg, float((d[2] - c * bx**2) / bx), c)
        x = np.linspace(0.05, 2.05, 25)
        data = []
        for cam in cams:
            uv, _ = project_base(cam, cur.points(x))
            nrm = rng.normal(size=(len(x), 2))
            nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
            data.append((cam, uv + rng.normal(0, 0.2, uv.shape), nrm, x))
        datas.append(data)
        As.append(A)
    prob = F._JointProblem(datas, As)
    p = np.array([float(np.arctan2(d[1], d[0])) + 1e-3, -0.52, 7e-4,
                  float(np.arctan2(d[1], d[0])) + 0.012, -0.5, 6.5e-4])
    r, J = prob.fun(p), prob.jac(p)
    r_ref = np.zeros_like(r)
    J_ref = np.zeros_like(J)
    for R, t, cam, cj, rows, uv, nrm, x, Ab in prob.groups:  # the per-camera form
        g, a, c = p[3 * cj], p[3 * cj + 1], p[3 * cj + 2]
        rc, Jc = F._curve_rows(R, t, cam, Ab, np.cos(g), np.sin(g), a, c, uv, nrm, x)
        r_ref[rows] = rc
        for k in range(3):
            J_ref[rows, 3 * cj + k] = Jc[:, k]
    np.testing.assert_allclose(r, r_ref, rtol=0, atol=1e-12 * np.abs(r_ref).max())
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-12 * np.abs(J_ref).max())
    fd = np.zeros_like(J)
    for k, h in enumerate([1e-6, 1e-6, 1e-8] * 2):
        e = np.zeros(len(p))
        e[k] = h
        fd[:, k] = (F._JointProblem._evaluate(prob, p + e)[0]
                    - F._JointProblem._evaluate(prob, p - e)[0]) / (2 * h)
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-6 * np.abs(J).max())


def test_u_A_jacobian_matches_finite_differences_and_the_basis_is_orthonormal() -> None:
    """The analytic ``d u_A / d (gamma, a)`` of the cable fit's covariance against central
    differences of :func:`u_A_from_params` (1e-9), at slopes of either sign; the tangent
    basis (its cross product written out) is orthonormal, right-handed with ``u`` and equal
    to numpy's cross product."""
    from cdpr_perception.cable_curve import u_A_from_params, u_A_jacobian
    from cdpr_perception.measurement import tangent_basis

    for gamma, a in ((0.63, -0.52), (-2.4, 0.8), (3.1, 0.0)):
        fd = np.column_stack([
            (u_A_from_params(gamma + h[0], a + h[1]) - u_A_from_params(gamma - h[0], a - h[1]))
            / 2e-6 for h in ((1e-6, 0.0), (0.0, 1e-6))])
        np.testing.assert_allclose(u_A_jacobian(gamma, a), fd, atol=1e-9)
        u = u_A_from_params(gamma, a)
        E = tangent_basis(u)
        np.testing.assert_allclose(E @ E.T, np.eye(2), atol=1e-15)
        np.testing.assert_allclose(E @ u, 0.0, atol=1e-15)
        np.testing.assert_allclose(E[1], np.cross(u, E[0]), atol=1e-16)
