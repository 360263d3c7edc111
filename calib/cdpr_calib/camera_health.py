"""Bumped or drifting camera detection from the platform views of every frame.

In every frame each pose camera sees the platform target, and the other cameras say where the
platform is. Linearised at the platform pose of the admitted cameras, camera ``c``'s corner
residuals ``r_c`` (pred - meas, (2n,)) with the pose re-estimated from the *other* cameras
only are

    r_c' = r_c + Jp_c dp_others,      S_c = sigma_c^2 I + Jp_c H_others^-1 Jp_c^T,

and a move ``delta`` (6,) of the camera (right perturbation of ``T_base_cam``, GTSAM's chart)
shows as ``r_c' = -Jc delta + noise(S_c)``. Each frame thus gives the information
``L_t = Jc^T S_c^-1 Jc`` and ``b_t = Jc^T S_c^-1 r_c'`` about ``delta``
(:func:`frame_information`).

Test: the last ``window`` frames' estimate ``delta_W`` (information ``L_W``) against the
reference ``delta_R`` of every earlier frame since the camera was (re)admitted, which starts
at the rig's value with the rig's own covariance (``cov_T_base_cam``, the prior-predicted
spread) as information. Under "no change", ``T = (delta_W - delta_R)^T (L_W^-1 + L_R^-1)^-1
(delta_W - delta_R)`` is chi-square with 6 degrees of freedom; a camera is flagged when ``T``
exceeds the chi-square quantile of ``false_alarm`` (per camera and frame), not a pixel
threshold. A slow drift is caught too: the reference, the mean since admission, lags behind the
window.

A flagged camera is excluded from the pose (it no longer enters the others' references or the
platform pose), its pose is re-estimated from ``reestimate_frames`` frames of its own views
against the platform pose of the admitted cameras (with a weak prior, ``bump_sigma``), moved
there, and re-admitted with the re-estimate's covariance as its new reference. Events carry
the frame, the time and the size (rotation, camera centre displacement).

Noise: the corner sigma per camera is given (the refinement's or the calibration's estimate);
a corner beyond ``huber_k`` sigma is down-weighted (Huber) so that a single bad corner does not
raise an alarm.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np
from scipy.stats import chi2

from cdpr_core.types import FloatArray

from .projection import observation_jacobians


@dataclass
class HealthOptions:
    """Settings of :class:`CameraHealthMonitor`.

    Attributes
    ----------
    window : int
        Frames of the test window.
    false_alarm : float
        Probability of a false alarm per camera and frame under "no change" (sets the
        chi-square threshold: 1e-6 -> 38.3 with 6 degrees of freedom).
    reestimate_frames : int
        Frames of a flagged camera's own views used to re-estimate its pose.
    bump_sigma : (float, float)
        Prior 1-sigma of a bump for the re-estimation: rotation [rad], translation [m].
    huber_k : float
        Corner residuals beyond ``huber_k`` sigma are Huber down-weighted.
    min_corners : int
        Views with fewer corners are ignored.
    pose_iterations : int
        Gauss-Newton iterations of the admitted cameras' platform pose per frame.
    learn_frames : int
        A camera is tested once its reference holds this many frames (after start-up and
        after re-admission).
    reference_frames : float
        Memory of the reference [frames]: its information is forgotten by the factor
        ``1 - 1 / reference_frames`` per frame (0: never), so that it follows what varies
        slowly with the platform's position (the other cameras' residual calibration errors
        make a camera's apparent offset depend on where the platform is).
    floor_px : float
        Systematic corner error [px] that does not average over frames (the rig's residual
        inconsistency, which changes as boards come into and out of view): the window and
        the reference each get the covariance of one frame's estimate at this noise
        (``(floor_px / sigma)^2 L_frame^-1``) added.
    probation_frames : int
        After its re-admission a camera serves the pose but not, for this many frames, the
        other cameras' tests (unless they have no other partner): a camera that keeps
        drifting would otherwise move their leave-one-out pose and raise alarms on them. When
        it joins their tests, their references are learned again (``learn_frames``).
    """

    window: int = 10
    false_alarm: float = 1e-6
    reestimate_frames: int = 30
    bump_sigma: tuple[float, float] = (np.radians(1.0), 0.05)
    huber_k: float = 3.0
    min_corners: int = 6
    pose_iterations: int = 1
    learn_frames: int = 30
    reference_frames: float = 100.0
    floor_px: float = 0.015
    probation_frames: int = 100

    @property
    def threshold(self) -> float:
        """Chi-square (6 dof) threshold of the test."""
        return float(chi2.isf(self.false_alarm, 6))


@dataclass
class CameraEvent:
    """A camera flagged (``kind='flagged'``) or re-admitted (``'readmitted'``).

    Attributes
    ----------
    camera, kind : str
    frame_id : int
    time_s : float
        Time of the frame [s].
    statistic : float
        Test statistic when flagged (chi-square, 6 dof); 0 when re-admitted.
    rotation_deg, translation_mm : float
        Size of the change: when flagged, the window's estimate against the reference; when
        re-admitted, the re-estimated move of the camera (rotation, camera centre). For a
        distant target a rotation and a sideways move of the camera look alike, so the split
        between the two is poorly determined; ``shift_px`` is not.
    shift_px : float
        RMS displacement [px] of the camera's corners in the image that the change causes
        (in the frame of the event).
    """

    camera: str
    kind: str
    frame_id: int
    time_s: float
    statistic: float
    rotation_deg: float
    translation_mm: float
    shift_px: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        """Plain-data form."""
        return dict(self.__dict__)


@dataclass
class HealthStatus:
    """Outcome of one frame.

    Attributes
    ----------
    frame_id : int
    admitted : list[str]
        Cameras the pose may use.
    excluded : list[str]
        Cameras being re-estimated (the measurement is degraded).
    statistic : dict[str, float]
        Test statistic per tested camera.
    events : list[CameraEvent]
        Events of this frame.
    T_base_platform : (4, 4) or None
        Platform pose of the admitted cameras (Gauss-Newton from the given pose).
    """

    frame_id: int
    admitted: list[str]
    excluded: list[str]
    statistic: dict[str, float] = field(default_factory=dict)
    events: list[CameraEvent] = field(default_factory=list)
    T_base_platform: FloatArray | None = None

    @property
    def degraded(self) -> bool:
        """True while a camera is excluded."""
        return bool(self.excluded)


@dataclass
class _View:
    r: FloatArray  # (2n,) pred - meas
    Jc: FloatArray  # (2n, 6)
    Jp: FloatArray  # (2n, 6)
    w: FloatArray  # (2n,) inverse variances (Huber-weighted)


@dataclass
class _CamState:
    T_base_cam: FloatArray
    intr: FloatArray
    sigma_px: float
    L_ref: FloatArray
    b_ref: FloatArray
    win: deque[tuple[FloatArray, FloatArray]]
    excluded: bool = False
    L_est: FloatArray = field(default_factory=lambda: np.zeros((6, 6)))
    b_est: FloatArray = field(default_factory=lambda: np.zeros(6))
    n_est: int = 0
    n_ref: int = 0
    probation: int = 0
    T_at_flag: FloatArray | None = None


def _huber_w(z: FloatArray, k: float) -> FloatArray:
    a = np.abs(z)
    return np.asarray(np.where(a <= k, 1.0, k / np.maximum(a, 1e-12)))


def _view(T_cam: FloatArray, intr: FloatArray, T_plat: FloatArray, p: FloatArray,
          uv: FloatArray, sigma: float, huber_k: float) -> _View:
    pred, J_c, J_b, _ = observation_jacobians(T_cam, T_plat, p, intr)
    r = (pred - uv).reshape(-1)
    norms = np.repeat(np.linalg.norm((pred - uv), axis=1) / sigma, 2)
    w = _huber_w(norms, huber_k) / sigma**2
    return _View(r, J_c.reshape(-1, 6), J_b.reshape(-1, 6), w)


def frame_information(v: _View, H_others: FloatArray, g_others: FloatArray
                      ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Information ``L`` (6, 6) and vector ``b`` (6,) about a camera's move from one view,
    the platform pose re-estimated from the other cameras (information ``H_others`` (6, 6),
    gradient ``g_others`` (6,) at the linearisation point); see the module docstring.

    ``S^-1`` by Woodbury: ``W - W Jp (H_others + Jp^T W Jp)^-1 Jp^T W`` with ``W`` the
    corners' inverse variances.
    """
    dp = -np.linalg.solve(H_others, g_others)
    r = v.r + v.Jp @ dp
    WJp = v.Jp * v.w[:, None]
    M = np.linalg.inv(H_others + v.Jp.T @ WJp)

    def s_inv(x: FloatArray) -> FloatArray:
        Wx = x * v.w[:, None] if x.ndim == 2 else x * v.w
        return np.asarray(Wx - WJp @ (M @ (WJp.T @ x)))

    SJc = s_inv(v.Jc)
    return np.asarray(v.Jc.T @ SJc), np.asarray(SJc.T @ r)


def _shift_px(v: _View, delta: FloatArray) -> float:
    """RMS corner displacement [px] in the image caused by a camera move ``delta``."""
    d = (v.Jc @ delta).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _size(delta: FloatArray, T_base_cam: FloatArray) -> tuple[float, float]:
    """Rotation [deg] and camera-centre displacement [mm] of a right perturbation."""
    Tn = T_base_cam @ gtsam.Pose3.Expmap(delta).matrix()
    return (float(np.degrees(np.linalg.norm(delta[:3]))),
            float(1e3 * np.linalg.norm(Tn[:3, 3] - T_base_cam[:3, 3])))


class CameraHealthMonitor:
    """Per-frame bumped/drifting camera test and re-estimation (see module docstring).

    Parameters
    ----------
    cameras : dict[str, dict]
        Per pose camera: ``T_base_cam`` (4, 4), ``intrinsics`` (9,), ``cov_T_base_cam_right``
        (6, 6, GTSAM right chart; None: the weak ``bump_sigma`` prior) and ``sigma_px``.
    options : HealthOptions, optional
    """

    def __init__(self, cameras: dict[str, dict[str, Any]], options: HealthOptions | None = None
                 ) -> None:  # fmt: skip
        self.opts = options or HealthOptions()
        self.events: list[CameraEvent] = []
        self._bump_info = np.diag(1.0 / np.repeat(np.asarray(self.opts.bump_sigma) ** 2, 3))
        self.cams: dict[str, _CamState] = {}
        for name, d in cameras.items():
            cov = d.get("cov_T_base_cam_right")
            L0 = self._bump_info.copy() if cov is None else np.linalg.inv(np.asarray(cov))
            self.cams[name] = _CamState(
                np.asarray(d["T_base_cam"], float).copy(), np.asarray(d["intrinsics"], float),
                float(d["sigma_px"]), L0, np.zeros(6), deque(maxlen=self.opts.window))

    @property
    def admitted(self) -> list[str]:
        """Cameras the pose may use now."""
        return [n for n, s in self.cams.items() if not s.excluded]

    def T_base_cam(self, name: str) -> FloatArray:
        """The monitor's current pose of a camera (re-estimated after a bump), (4, 4)."""
        return self.cams[name].T_base_cam.copy()

    def _pose(self, T: FloatArray, views: dict[str, tuple[FloatArray, FloatArray]],
              names: list[str]) -> FloatArray:
        for _ in range(self.opts.pose_iterations):
            H, g = np.zeros((6, 6)), np.zeros(6)
            for n in names:
                s = self.cams[n]
                v = _view(s.T_base_cam, s.intr, T, *views[n], s.sigma_px, self.opts.huber_k)
                H += v.Jp.T @ (v.Jp * v.w[:, None])
                g += v.Jp.T @ (v.w * v.r)
            T = T @ gtsam.Pose3.Expmap(-np.linalg.solve(H, g)).matrix()
        return T

    def update(self, frame_id: int, time_s: float, T_base_platform: FloatArray | None,
               views: dict[str, tuple[FloatArray, FloatArray]]) -> HealthStatus:
        """Process one frame.

        Parameters
        ----------
        frame_id : int
        time_s : float
            Time of the frame [s].
        T_base_platform : (4, 4) or None
            Platform pose estimate (e.g. perception's); None: nothing is tested.
        views : dict[str, ((n, 3), (n, 2))]
            Per camera the platform corners ``p_platform`` [m] and their pixels [px].

        Returns
        -------
        HealthStatus
        """
        views = {n: v for n, v in views.items()
                 if n in self.cams and len(v[1]) >= self.opts.min_corners}
        status = HealthStatus(frame_id, self.admitted,
                              [n for n, s in self.cams.items() if s.excluded])
        adm = [n for n in self.admitted if n in views]
        if T_base_platform is None or not adm or \
                (len(adm) < 2 and not any(self.cams[n].excluded for n in views)):
            return status
        T = self._pose(np.asarray(T_base_platform, float), views, adm)
        status.T_base_platform = T
        lin = {n: _view(self.cams[n].T_base_cam, self.cams[n].intr, T, *views[n],
                        self.cams[n].sigma_px, self.opts.huber_k) for n in views}
        H = {n: v.Jp.T @ (v.Jp * v.w[:, None]) for n, v in lin.items()}
        g = {n: v.Jp.T @ (v.w * v.r) for n, v in lin.items()}

        def info(n: str, others: list[str]) -> tuple[FloatArray, FloatArray] | None:
            if not others:
                return None
            Ho = sum((H[o] for o in others), np.zeros((6, 6)))
            if np.linalg.cond(Ho) > 1e12:
                return None
            go = sum((g[o] for o in others), np.zeros(6))
            return frame_information(lin[n], Ho, go)

        def partners(n: str, pool: list[str]) -> list[str]:
            trusted = [o for o in pool if o != n and self.cams[o].probation == 0]
            return trusted or [o for o in pool if o != n]

        # tests of the admitted cameras (pose from the other admitted ones)
        fi = {n: info(n, partners(n, adm)) for n in adm}
        stats = {n: self._statistic(n, f) for n, f in fi.items() if f is not None}
        status.statistic = {n: s[0] for n, s in stats.items()}
        thr = self.opts.threshold
        worst = max(stats, key=lambda n: stats[n][0], default=None)
        if worst is not None and stats[worst][0] > thr:
            rot, tr = _size(stats[worst][1], self.cams[worst].T_base_cam)
            ev = CameraEvent(worst, "flagged", frame_id, time_s, stats[worst][0], rot, tr,
                             _shift_px(lin[worst], stats[worst][1]))
            self._exclude(worst)
            status.events.append(ev)
            adm = [n for n in adm if n != worst]
            fi = {n: info(n, partners(n, adm)) for n in adm}
        for n in adm:
            f_n = fi[n]
            if f_n is not None:
                self._push(n, f_n)
        # re-estimation of the excluded cameras against the admitted ones
        for n in [m for m in views if self.cams[m].excluded]:
            f = info(n, adm)
            if f is not None:
                ev2 = self._reestimate(n, f, frame_id, time_s, lin[n])
                if ev2 is not None:
                    status.events.append(ev2)
        for name, s in self.cams.items():
            if s.probation == 1:  # it now serves the others' tests: their partners change
                self._relearn_others(name)
            s.probation = max(0, s.probation - 1)
        self.events.extend(status.events)
        status.admitted = self.admitted
        status.excluded = [n for n, s in self.cams.items() if s.excluded]
        return status

    def _statistic(self, n: str, f: tuple[FloatArray, FloatArray]) -> tuple[float, FloatArray]:
        s = self.cams[n]
        if len(s.win) < self.opts.window - 1 or s.n_ref < self.opts.learn_frames:
            return 0.0, np.zeros(6)
        L_w = f[0] + sum((a for a, _ in s.win), np.zeros((6, 6)))
        b_w = f[1] + sum((b for _, b in s.win), np.zeros(6))
        ridge = 1e-9 * np.trace(L_w) * np.eye(6)
        d_w = -np.linalg.solve(L_w + ridge, b_w)
        d_r = -np.linalg.solve(s.L_ref, s.b_ref)
        n_w = len(s.win) + 1
        floor = 2.0 * n_w * (self.opts.floor_px / s.sigma_px) ** 2
        C = (1.0 + floor) * np.linalg.inv(L_w + ridge) + np.linalg.inv(s.L_ref)
        d = d_w - d_r
        return float(d @ np.linalg.solve(C, d)), d

    def _push(self, n: str, f: tuple[FloatArray, FloatArray]) -> None:
        s = self.cams[n]
        if len(s.win) == s.win.maxlen:
            old_L, old_b = s.win[0]
            keep = 1.0 - 1.0 / self.opts.reference_frames if self.opts.reference_frames else 1.0
            s.L_ref = keep * s.L_ref + old_L
            s.b_ref = keep * s.b_ref + old_b
            s.n_ref += 1
        s.win.append(f)

    def _relearn_others(self, n: str) -> None:
        """Restart the references of every camera but ``n`` (learned again from the next
        ``learn_frames`` frames)."""
        for m, o in self.cams.items():
            if m != n and not o.excluded:
                o.L_ref, o.b_ref, o.n_ref = self._bump_info.copy(), np.zeros(6), 0
                o.win.clear()

    def _exclude(self, n: str) -> None:
        s = self.cams[n]
        s.excluded = True
        s.T_at_flag = s.T_base_cam.copy()
        s.L_est, s.b_est, s.n_est = self._bump_info.copy(), np.zeros(6), 0
        s.win.clear()
        for m, o in self.cams.items():  # their windows saw the bumped camera in the pose
            if m != n:
                o.win.clear()

    def _reestimate(self, n: str, f: tuple[FloatArray, FloatArray], frame_id: int,
                    time_s: float, view: _View) -> CameraEvent | None:
        s = self.cams[n]
        s.L_est = s.L_est + f[0]
        s.b_est = s.b_est + f[1]
        s.n_est += 1
        if s.n_est < self.opts.reestimate_frames:
            return None
        delta = np.asarray(-np.linalg.solve(s.L_est, s.b_est), dtype=np.float64)
        s.T_base_cam = s.T_base_cam @ gtsam.Pose3.Expmap(delta).matrix()
        T0 = s.T_base_cam if s.T_at_flag is None else s.T_at_flag
        total = np.asarray(gtsam.Pose3(T0).localCoordinates(gtsam.Pose3(s.T_base_cam)))
        rot = float(np.degrees(np.linalg.norm(gtsam.Rot3.Logmap(
            gtsam.Rot3(T0[:3, :3]).between(gtsam.Rot3(s.T_base_cam[:3, :3]))))))
        tr = float(1e3 * np.linalg.norm(s.T_base_cam[:3, 3] - T0[:3, 3]))
        if _shift_px(view, delta) > 5.0:  # far from the linearisation point: once more
            s.L_est, s.b_est, s.n_est = self._bump_info.copy(), np.zeros(6), 0
            return None
        s.excluded = False
        s.probation = self.opts.probation_frames
        s.L_ref, s.b_ref, s.n_ref = s.L_est.copy(), np.zeros(6), s.n_est
        s.win.clear()
        return CameraEvent(n, "readmitted", frame_id, time_s, 0.0, rot, tr,
                           _shift_px(view, total))


__all__ = [
    "CameraEvent",
    "CameraHealthMonitor",
    "HealthOptions",
    "HealthStatus",
    "frame_information",
]
