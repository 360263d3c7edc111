"""``cdpr servo model|sim|table2`` and ``cdpr bench servo``."""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_core.atomic_io import write_text_atomic
from cdpr_core.progress import progress_bar


def _error(msg: str) -> Exception:
    from cdpr_cli.main import CliError

    return CliError(msg)


def _load(name: str) -> Any:
    from cdpr_servo.robot import RobotFileError, load_robot

    try:
        return load_robot(name)
    except RobotFileError as exc:
        raise _error(str(exc)) from None


def _print(obj: Any, as_json: bool) -> None:
    if as_json:
        print(json.dumps(obj))
    else:
        for key, val in obj.items():
            print(f"{key}: {val}")


# ---- servo model ------------------------------------------------------------------------
def _model(args: argparse.Namespace) -> int:
    from cdpr_servo.cable_parabolic import CableModelError, cable_state
    from cdpr_servo.kinematics import KinematicsError, massless_jacobian, sagging_jacobian
    from cdpr_servo.robot import pose_matrix
    from cdpr_servo.statics import InfeasiblePoseError, tension_distribution

    robot = _load(args.robot)
    T = pose_matrix(np.asarray(args.position, float), np.asarray(args.rotvec, float))
    try:
        if args.theta_bx is not None:
            if len(args.theta_bx) != robot.n_cables:
                raise _error(
                    f"--theta-bx needs {robot.n_cables} values (one per cable), "
                    f"got {len(args.theta_bx)}"
                )
            H = np.asarray(args.theta_bx, float)
        else:
            H = tension_distribution(robot, T, method=args.tension_method)
        st = cable_state(robot, T, H)
        D_a, D_s = sagging_jacobian(robot, T, st.u_A_base, st.tension_A_N)
        D_m = massless_jacobian(robot, T)
    except (InfeasiblePoseError, CableModelError, KinematicsError) as exc:
        raise _error(str(exc)) from None
    cables = [
        {
            "cable": i + 1,
            "length_m": float(st.length_m[i]),
            "chord_m": float(st.L_m[i]),
            "theta_bx_N": float(st.theta_bx_N[i]),
            "tension_A_N": float(st.tension_A_N[i]),
            "tension_B_N": float(st.tension_B_N[i]),
            "u_A_base": [float(v) for v in st.u_A_base[i]],
            "beta0_deg": math.degrees(float(st.beta0_rad[i])),
            "beta_deg": math.degrees(float(st.beta_rad[i])),
            "dbeta_deg": math.degrees(float(st.beta_rad[i] - st.beta0_rad[i])),
        }
        for i in range(robot.n_cables)
    ]
    out = {
        "robot": robot.name,
        "position_m": [float(v) for v in args.position],
        "rotvec_rad": [float(v) for v in args.rotvec],
        "tension_source": "given" if args.theta_bx is not None else args.tension_method,
        "cables": cables,
        "D_a": D_a.tolist(),
        "D_s": D_s.tolist(),
        "D_a_massless": D_m.tolist(),
        "twist": "(linear velocity of the platform-frame origin, angular velocity), base frame",
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{robot.name} at {args.position} m, rotvec {args.rotvec} rad")
        print(" i  length_m   theta_bx_N  tension_A_N  beta0_deg  dbeta_deg")
        for c in cables:
            print(
                f"{c['cable']:2d}  {c['length_m']:8.4f}  {c['theta_bx_N']:10.2f}  "
                f"{c['tension_A_N']:10.2f}  {c['beta0_deg']:9.3f}  {c['dbeta_deg']:9.4f}"
            )
        print("D_a =\n", np.array2string(D_a, precision=5))
    return 0


# ---- servo sim --------------------------------------------------------------------------
def _sim(args: argparse.Namespace) -> int:
    from cdpr_servo import plots
    from cdpr_servo.closed_loop import (
        SimConfig,
        nominal_convergence_time_s,
        save_result,
        table3_statistics,
    )
    from cdpr_servo.measurement_noise import NoiseModel

    if args.seeds < 1:
        raise _error("--seeds must be at least 1")
    robot = _load(args.robot)  # a bad robot is a clear error before any run
    cfg = SimConfig(
        robot=args.robot,
        estimator=args.estimator,
        control_law=args.control_law,
        noise=NoiseModel() if args.measure == "noise" else NoiseModel.none(),
        plant=args.plant,
    )
    if args.duration is not None:
        cfg = replace(cfg, duration_s=args.duration)
    if args.period is not None:
        cfg = replace(cfg, period_s=args.period)
    if args.gain is not None:
        cfg = replace(cfg, pbvs=replace(cfg.pbvs, gain=args.gain))
    if args.feature is not None:
        cfg = replace(cfg, pbvs=replace(cfg.pbvs, feature=args.feature))
    if args.tension_gain is not None:
        cfg = replace(cfg, tension_gain_per_s=args.tension_gain)
    if args.translation_sampling is not None:
        cfg = replace(cfg, noise=replace(cfg.noise, translation_sampling=args.translation_sampling))
    for flag, field, unit in (("noise_translation_mm", "translation_max_m", 1e-3),
                              ("noise_rotation_deg", "rotation_max_rad", math.pi / 180),
                              ("noise_tangent_deg", "tangent_max_rad", math.pi / 180),
                              ("noise_bias_mm", "bias_translation_sigma_m", 1e-3),
                              ("noise_bias_deg", "bias_rotation_sigma_rad", math.pi / 180),
                              ("noise_bias_time_s", "bias_time_s", 1.0)):
        if getattr(args, flag) is not None:
            cfg = replace(cfg, noise=replace(cfg.noise, **{field: getattr(args, flag) * unit}))
    if args.measure == "render":
        from cdpr_cli.loop_cmds import sim_render

        stats = sim_render(args, cfg, robot)
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            write_text_atomic(args.out / "summary.json", json.dumps(stats, indent=2))
        _print(stats, args.json)
        return 0
    from cdpr_cli.execution import cli_executor
    from cdpr_servo.sim_tasks import run_seed

    runs = []
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    with cli_executor(args) as ex:
        results = ex.map(run_seed, seeds, shared=(cfg, args.out is not None))
        for r in progress_bar(results, total=len(seeds), desc="servo sim",
                              enabled=args.seeds >= 2):  # fmt: skip
            s = seeds[r.index]
            if not r.ok:
                raise _error(f"cannot run the simulation of {args.robot} (seed {s}): {r.error}")
            res = r.value
            runs.append(res.summary if args.out is not None else res)
            if args.out is not None:
                save_result(res, args.out, f"seed{s}")
                if s == args.first_seed:
                    plots.plot_run(res, args.out, f"seed{s}")
    stats = table3_statistics(cfg, runs)
    t_conv = nominal_convergence_time_s(cfg) if args.measure == "noise" else 0.0
    stats["holding_time_s"] = cfg.duration_s - t_conv if math.isfinite(t_conv) else None
    stats["measure"] = args.measure
    stats["plant"] = args.plant
    stats["tension_gain_per_s"] = cfg.tension_gain_per_s
    stats["feature"] = cfg.pbvs.feature
    stats["messages"] = [r["message"] for r in runs if r["message"]]
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.out / "summary.json", json.dumps(stats, indent=2))
    _print(stats, args.json)
    return 0


# ---- servo table2 -----------------------------------------------------------------------
def _table2(args: argparse.Namespace) -> int:
    from cdpr_servo.table2 import table2

    out = table2(args.tension_method)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"dβ_i = β_i − β0_i at the desired pose (deg), tensions: {out['tension_method']}")
        for c in out["cases"]:
            ours = " ".join(f"{v:5.2f}" for v in c["dbeta_deg"])
            paper = " ".join(f"{v:5.2f}" for v in c["paper_dbeta_deg"])
            print(f"{c['robot']:22s} ours  {ours}\n{'':22s} paper {paper}")
    return 0


# ---- bench servo ------------------------------------------------------------------------
def _bench(args: argparse.Namespace) -> int:
    from cdpr_servo.cable_parabolic import cable_state
    from cdpr_servo.estimator import integrate_twist
    from cdpr_servo.kinematics import sagging_jacobian
    from cdpr_servo.robot import euler_xyz_deg_to_rotvec
    from cdpr_servo.statics import tension_distribution

    robot = _load(args.robot)
    T = robot.task_pose([2.0, 1.0, 1.0], euler_xyz_deg_to_rotvec([0.0, 10.0, 20.0]))
    H = tension_distribution(robot, T, method="centroid")
    st = cable_state(robot, T, H)
    u_A, tA = st.u_A_base, st.tension_A_N
    h = 1e-6

    def fd_jacobian() -> np.ndarray:
        _, D_s = sagging_jacobian(robot, T, u_A, tA)
        J = np.empty((robot.n_cables, 6))
        for j in range(6):
            e = np.zeros(6)
            e[j] = 1.0
            lp = cable_state(robot, integrate_twist(T, e, h), H + h * (D_s @ e)).length_m
            lm = cable_state(robot, integrate_twist(T, e, -h), H - h * (D_s @ e)).length_m
            J[:, j] = (lp - lm) / (2 * h)
        return J

    n = args.repeat
    D_a, _ = sagging_jacobian(robot, T, u_A, tA)
    t0 = time.perf_counter()
    for _ in range(n):
        sagging_jacobian(robot, T, u_A, tA)
    t_da = (time.perf_counter() - t0) / n
    J = fd_jacobian()
    t0 = time.perf_counter()
    for _ in range(max(n // 4, 1)):
        fd_jacobian()
    t_fd = (time.perf_counter() - t0) / max(n // 4, 1)
    out = {
        "robot": robot.name,
        "cables": robot.n_cables,
        "repeat": n,
        "D_a_time_us": 1e6 * t_da,
        "finite_difference_time_us": 1e6 * t_fd,
        "speedup": t_fd / t_da,
        "max_rel_diff": float(np.max(np.abs(D_a - J)) / np.max(np.abs(J))),
        "goal_D_a_time_us": 100.0,
        "goal_speedup": 20.0,
        "note": "finite differences include one D_s evaluation (the tension-rate direction)",
    }
    _print(out, args.json)
    return 0


def register(commands: Any, bench: Any) -> None:
    """Register ``servo model|sim|table2`` and ``bench servo``."""
    from cdpr_cli.execution import add_executor_args
    from cdpr_cli.main import add_jobs_option

    servo = commands.add_parser("servo", help="sagging-cable model, visual servo, simulation")
    sub = servo.add_subparsers(dest="servo_command", required=True, metavar="WHAT")

    p = sub.add_parser("model", help="cable states, D_a, D_s and the massless D_a at a pose")
    p.add_argument("--robot", default="cogiro", help="preset name or robot.yaml")
    p.add_argument(
        "--position",
        nargs=3,
        type=float,
        required=True,
        metavar=("X", "Y", "Z"),
        help="T_base_platform translation, m (base frame of the preset)",
    )
    p.add_argument(
        "--rotvec",
        nargs=3,
        type=float,
        default=[0.0, 0.0, 0.0],
        metavar=("RX", "RY", "RZ"),
        help="T_base_platform rotation vector, rad",
    )
    p.add_argument(
        "--theta-bx",
        nargs="+",
        type=float,
        default=None,
        metavar="T",
        help="horizontal tensions ϑ_Bx, N, one per cable (default: distribution)",
    )
    p.add_argument("--tension-method", choices=["centroid", "min_norm"], default="centroid",
                   help="tension distribution of the redundant cables")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_model)

    p = sub.add_parser("sim", help="closed-loop simulation (Table III settings by default)")
    p.add_argument("--robot", default="cogiro", help="preset name or robot.yaml")
    p.add_argument("--measure", choices=["noise", "none", "render"], default="noise",
                   help="measured pose: the paper's noise, the true pose, or rendered images")
    p.add_argument("--plant", choices=["model", "catenary"], default="model",
                   help="simulated robot: the controller's parabolic model or elastic catenaries")
    p.add_argument("--estimator", choices=["none", "smoother"], default="none",
                   help="pose fed to the control law: raw measurement or GTSAM smoother")
    p.add_argument("--control-law", choices=["sagging", "massless"], default="sagging",
                   help="D_a with the cables' weight, or the massless-cable model")
    p.add_argument("--seeds", type=int, default=1, help="number of seeds (runs)")
    p.add_argument("--first-seed", type=int, default=0, help="seed of the first run")
    p.add_argument("--duration", type=float, default=None, help="run length, s")
    p.add_argument("--period", type=float, default=None, help="control period, s")
    p.add_argument("--gain", type=float, default=None, help="λ, 1/s")
    p.add_argument("--feature", choices=["paper", "straight"], default=None,
                   help="pose feature of the PBVS (None: the configuration's, paper)")
    p.add_argument(
        "--tension-gain",
        type=float,
        default=None,
        help="internal-force loop gain, 1/s (0: the paper's law alone)",
    )
    p.add_argument("--translation-sampling", choices=["ball", "cube"], default=None,
                   help="shape of the translation noise (None: the noise model's)")
    p.add_argument("--noise-translation-mm", type=float, default=None,
                   help="noise model: translation bound, mm (default 50)")
    p.add_argument("--noise-rotation-deg", type=float, default=None,
                   help="noise model: rotation bound, deg (default 2)")
    p.add_argument("--noise-tangent-deg", type=float, default=None,
                   help="noise model: tangent deflection bound, deg (default 0.2)")
    p.add_argument("--noise-bias-mm", type=float, default=None,
                   help="noise model: slow pose bias, 1 sigma per axis, mm (default 0: none)")
    p.add_argument("--noise-bias-deg", type=float, default=None,
                   help="noise model: slow rotation bias, 1 sigma per axis, deg (default 0)")
    p.add_argument("--noise-bias-time-s", type=float, default=None,
                   help="noise model: the bias's correlation time, s (default inf: constant)")
    p.add_argument("--out", type=Path, default=None, help="folder for history and plots")
    add_jobs_option(p, "runs (seeds) in parallel")
    add_executor_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    from cdpr_cli import loop_cmds

    loop_cmds.add_render_options(p)
    p.set_defaults(func=_sim)

    p = sub.add_parser("table2", help="dβ at the desired pose for the paper's four sizes")
    p.add_argument("--tension-method", choices=["centroid", "min_norm"], default="centroid",
                   help="tension distribution of the redundant cables")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_table2)

    p = bench.add_parser("servo", help="time D_a against a finite-difference Jacobian")
    p.add_argument("--robot", default="cogiro", help="preset name or robot.yaml")
    p.add_argument("--repeat", type=int, default=2000, help="timed evaluations")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_bench)
    loop_cmds.register_bench(bench)
