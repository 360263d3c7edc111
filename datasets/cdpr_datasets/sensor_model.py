"""Sensor model of the renderer: radiance -> 8-bit grey image.

Radiance (albedo x shading, 1 = white paper in full light) -> electrons
``e = full_well * white_level * radiance * vignetting(u, v)`` -> lens PSF (Gaussian,
``psf_sigma_px``) -> shot noise (Gaussian approximation of Poisson, variance ``e``) + read noise
(``read_noise_e``) -> quantisation to ``bits`` with ``full_well`` at the top code.
:class:`SensorParams` holds the parameters, :data:`NOISE_PRESETS` the named presets.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]


@dataclass(frozen=True)
class SensorParams:
    """Image formation parameters (defaults: the ``ideal`` preset, sensor noise only).

    Attributes
    ----------
    supersample : rays per pixel along each axis for quads (box anti-aliasing filter).
    psf_sigma_px : Gaussian lens PSF sigma, px (0 disables).
    full_well_e : full-well capacity, electrons; the top 8-bit code.
    white_level : fraction of the full well that a white surface in full light reaches
        (exposure; mid-grey ~ 0.4).
    read_noise_e : read noise sigma, electrons.
    shot_noise : photon shot noise on/off.
    bits : output quantisation (8).
    vignetting : relative fall-off at the image corner, ``V = 1 - vignetting (r / r_corner)^2``.
    motion_blur_samples : sub-exposure states averaged when a frame gives several.
    occluders : random occluding blobs drawn over the moving targets per image.
    f_number : lens f-number N of the thin-lens depth of field (0: pinhole, no defocus);
        defocus blur from each pixel's depth, :mod:`cdpr_datasets.depth_of_field`.
    focus_pose_m, focus_stereo_m : focus distance (m) of the pose / stereo cameras.
    focus_m : per-camera focus distance overrides ``((camera, metres), ...)``.
    pixel_pitch_um : pitch of the rendered pixels, um (the focal length in metres is
        ``fx * pitch``; a set rendered at resolution scale k uses ``pitch / k``).
    illum_gain_sigma : sigma of the relative illumination gain of a frame (0: constant).
    illum_gradient : sigma of the relative illumination change across the image (a linear
        ramp in a random direction per frame; 0: none), :mod:`cdpr_datasets.frame_effects`.
    jpeg_quality : JPEG quality the camera's images go through (1..100; 0: lossless).
    rolling_shutter_s : readout time of a rolling-shutter frame, s (0: global shutter); the
        rows are rendered in ``rolling_bands`` bands, each at the state of its readout time
        (:mod:`cdpr_datasets.rolling_shutter`; sequences).
    """

    supersample: int = 3
    psf_sigma_px: float = 0.8
    full_well_e: float = 10000.0
    white_level: float = 0.8
    read_noise_e: float = 3.0
    shot_noise: bool = True
    bits: int = 8
    vignetting: float = 0.15
    motion_blur_samples: int = 1
    occluders: int = 0
    f_number: float = 0.0
    focus_pose_m: float = 9.0
    focus_stereo_m: float = 2.3
    focus_m: tuple[tuple[str, float], ...] = ()
    pixel_pitch_um: float = 3.45
    illum_gain_sigma: float = 0.0
    illum_gradient: float = 0.0
    jpeg_quality: int = 0
    rolling_shutter_s: float = 0.0
    rolling_bands: int = 16

    def __post_init__(self) -> None:
        if self.supersample < 1 or self.supersample > 8:
            raise ValueError("supersample must be in 1..8")
        if self.psf_sigma_px < 0 or self.read_noise_e < 0 or self.full_well_e <= 0:
            raise ValueError("psf_sigma_px and read_noise_e must be >= 0, full_well_e > 0")
        if not 0 < self.white_level <= 1.5:
            raise ValueError("white_level must be in (0, 1.5]")
        if not 0 <= self.vignetting < 1:
            raise ValueError("vignetting must be in [0, 1)")
        if self.bits not in (8,):
            raise ValueError("only 8-bit output is supported")
        if self.motion_blur_samples < 1 or self.occluders < 0:
            raise ValueError("motion_blur_samples >= 1 and occluders >= 0 required")
        if self.f_number < 0 or self.pixel_pitch_um <= 0:
            raise ValueError("f_number must be >= 0 and pixel_pitch_um > 0")
        focus = [self.focus_pose_m, self.focus_stereo_m, *(m for _, m in self.focus_m)]
        if min(focus) <= 0.05:
            raise ValueError("focus distances must be > 0.05 m")
        if self.illum_gain_sigma < 0 or self.illum_gradient < 0:
            raise ValueError("illum_gain_sigma and illum_gradient must be >= 0")
        if self.rolling_shutter_s < 0 or not 1 <= self.rolling_bands <= 4096:
            raise ValueError("rolling_shutter_s must be >= 0 and rolling_bands in 1..4096")
        if not 0 <= self.jpeg_quality <= 100:
            raise ValueError("jpeg_quality must be in 0..100 (0: lossless)")

    def focus_distance_m(self, camera: str, role: str) -> float:
        """Focus distance (m) of a camera: its override, else its role's."""
        for name, m in self.focus_m:
            if name == camera:
                return float(m)
        return self.focus_pose_m if role == "pose" else self.focus_stereo_m

    @property
    def frame_effects(self) -> bool:
        """Whether a per-frame effect (defocus, illumination) needs the full-frame path."""
        return self.f_number > 0 or self.illum_gain_sigma > 0 or self.illum_gradient > 0


NOISE_PRESETS: dict[str, SensorParams] = {
    "clean": SensorParams(read_noise_e=0.0, shot_noise=False, vignetting=0.0),
    "ideal": SensorParams(),
    "nominal": SensorParams(
        f_number=4.0,
        focus_pose_m=9.0,
        focus_stereo_m=2.3,
        illum_gain_sigma=0.02,
        illum_gradient=0.05,
        jpeg_quality=90,
    ),  # fmt: skip
    "harsh": SensorParams(
        psf_sigma_px=1.5,
        white_level=0.25,
        read_noise_e=6.0,
        vignetting=0.35,
        motion_blur_samples=4,
        occluders=2,
    ),  # fmt: skip
}
"""``clean``: no noise, no vignetting (lens PSF 0.8 px and 8-bit quantisation only).
``ideal`` (the former ``nominal``: sensor noise only): a global-shutter industrial camera,
PSF 0.8 px, 10 ke- full well, white at 80 % (mid-grey ~ 40 %), 3 e- read noise, 15 %
vignetting. ``nominal`` (the default; a site that errs like a real one, sources in
``docs/datasets.md``, "Nominal site"): ``ideal`` plus f/4 lenses focused at 9 m (pose
cameras) and 2.3 m (stereo pairs), 2 % illumination gain and 5 % gradient changes between
frames, JPEG at quality 90; the set-level errors (surveyed board poses, a bowed hand-held
board) that go with it are in :data:`cdpr_datasets.site_errors.SITE_ERROR_PRESETS`.
``harsh``: defocus (PSF 1.5 px), low light (white at 25 %), 6 e- read noise, 35 % vignetting,
motion blur over 4 sub-exposures, 2 random occluders over the moving targets."""

RENAMED_PRESETS: dict[str, str] = {"realistic": "nominal"}
"""Former preset names and what they are called now (``realistic`` became ``nominal``; the
former ``nominal`` is ``ideal``)."""


def unknown_preset_message(name: str) -> str:
    """The error message for a noise preset name that is not in :data:`NOISE_PRESETS`."""
    if name in RENAMED_PRESETS:
        return (f"noise preset '{name}' is now called '{RENAMED_PRESETS[name]}' (the former "
                f"'nominal', sensor noise only, is 'ideal')")
    return f"unknown noise preset '{name}'; known: {sorted(NOISE_PRESETS)}"


def sensor_preset(name: str) -> SensorParams:
    """The sensor parameters of a noise preset (ValueError naming the known presets)."""
    if name not in NOISE_PRESETS:
        raise ValueError(unknown_preset_message(name))
    return NOISE_PRESETS[name]


def sensor_to_dict(s: SensorParams) -> dict[str, Any]:
    """Plain-data form of the sensor parameters (manifest)."""
    d = asdict(s)
    d["focus_m"] = {str(n): float(m) for n, m in s.focus_m}
    return d


def at_resolution(s: SensorParams, resolution_scale: float) -> SensorParams:
    """The sensor of cameras rendered at ``resolution_scale`` of their resolution: pixels
    ``1 / resolution_scale`` times wider (same lens, so the thin lens's blur in px scales
    with the image)."""
    return replace(s, pixel_pitch_um=s.pixel_pitch_um / resolution_scale)


def with_supersample(s: SensorParams, ss: int) -> SensorParams:
    """A copy with another supersampling factor."""
    return replace(s, supersample=ss)


def f32(a: Any) -> F32:
    """``a`` as a float32 array."""
    return np.asarray(a, dtype=np.float32)


_GAIN_MAPS: dict[tuple[float, float, float, int, int], F32] = {}


def gain_map(s: SensorParams, w: int, h: int) -> F32:
    """Electrons per unit radiance of each pixel (exposure x vignetting), (h, w) float32,
    read-only: one array per process for every camera of the same resolution and sensor
    (``full_well_e * white_level * (1 - vignetting r²)``, computed in place)."""
    key = (float(s.full_well_e), float(s.white_level), float(s.vignetting), int(w), int(h))
    if key not in _GAIN_MAPS:
        u = (np.arange(w, dtype=np.float32) - (w - 1) / 2) / ((w - 1) / 2)
        v = (np.arange(h, dtype=np.float32) - (h - 1) / 2) / ((h - 1) / 2)
        g = np.add(u[None, :] ** 2, v[:, None] ** 2)
        g /= 2.0
        g *= s.vignetting
        np.subtract(1.0, g, out=g)
        g *= s.full_well_e * s.white_level
        g.setflags(write=False)
        if len(_GAIN_MAPS) >= 8:
            _GAIN_MAPS.pop(next(iter(_GAIN_MAPS)))
        _GAIN_MAPS[key] = g
    return _GAIN_MAPS[key]


def noise_sigma(s: SensorParams, e: F32) -> F32 | None:
    """Per-pixel noise sigma (electrons) of the blurred electrons ``e``; ``None``: no noise."""
    if not (s.shot_noise or s.read_noise_e > 0):
        return None
    var = np.maximum(e, np.float32(0.0)) if s.shot_noise else np.zeros_like(e)
    if s.read_noise_e > 0:
        var += np.float32(s.read_noise_e**2)
    return np.asarray(cv2.sqrt(var), dtype=np.float32)


def quantise(s: SensorParams, e: F32, sd: F32 | None, rng: np.random.Generator,
             work: F32 | None = None) -> NDArray[np.uint8]:  # fmt: skip
    """Electrons plus Gaussian noise of sigma ``sd`` (seeded from ``rng``) -> 8-bit codes.

    ``work``: a float32 array of ``e``'s shape to draw the noise and sum in (overwritten;
    the same codes as without it, but a full frame's three fresh arrays are not allocated:
    their page faults cost more than the arithmetic)."""
    if sd is not None:
        noise = np.empty_like(e) if work is None else work
        cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
        cv2.randn(noise, np.zeros(1), np.ones(1))
        if work is None:
            e = f32(cv2.add(e, cv2.multiply(noise, sd)))
        else:
            cv2.multiply(noise, sd, dst=noise)
            cv2.add(e, noise, dst=noise)
            e = noise
    scale = (2**s.bits - 1) / s.full_well_e
    return np.asarray(cv2.convertScaleAbs(e, alpha=scale), dtype=np.uint8)


def electrons(s: SensorParams, rad: F32, gain: F32) -> F32:
    """Noise-free electrons through the lens PSF (replicated borders) of radiance ``rad``."""
    e = f32(cv2.multiply(rad, gain))
    if s.psf_sigma_px > 0:
        e = f32(cv2.GaussianBlur(e, (0, 0), s.psf_sigma_px, borderType=cv2.BORDER_REPLICATE))
    return e


def sensor_image(s: SensorParams, rad: F32, gain: F32, rng: np.random.Generator
                 ) -> NDArray[np.uint8]:  # fmt: skip
    """Radiance -> 8-bit image: gain, PSF, noise, quantisation."""
    e = electrons(s, rad, gain)
    return quantise(s, e, noise_sigma(s, e), rng)
