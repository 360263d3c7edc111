"""Compiled kernels of the sparse cable ridge (numba, ``nogil``, cached on disk).

:func:`sample_profiles` is :func:`cdpr_perception.cable_tangent.sample_cross_sections`,
:func:`profile_derivatives` the two Gaussian-derivative correlations of
:func:`cdpr_perception.cable_tangent.locate_ridge_1d` and :func:`abs_peaks` /
:func:`ridge_peaks` its per-row peak search, as loops: the numpy forms spend most of
their time in per-call overhead on small arrays and hold the GIL throughout, so the cables,
measured in a worker thread beside the pose, kept the pose thread waiting. The sampling
repeats the numpy form's arithmetic operation by operation (float32 positions, float64
interpolation weights as numpy promotes them: same profiles to the bit), the derivatives are
float64 sums. Compiled on first use and cached (``cache=True``): the first process on a
machine compiles (~1 s), later ones load from the cache; :func:`warm_up` does that at a
chosen time (the frame processor's construction) rather than on the first frame.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray


@numba.njit(cache=True, nogil=True)
def sample_profiles(image: NDArray[np.uint8], centres_uv: NDArray[np.float64],
                    normals_uv: NDArray[np.float64], half_length_px: int, along_px: int
                    ) -> NDArray[np.float64]:  # pragma: no cover - compiled
    """Grey profiles (n, 2 half_length_px + 1) across the cable (see
    :func:`cdpr_perception.cable_tangent.sample_cross_sections`): bilinear samples at
    ``centre + s normal + a tangent``, ``s = -half..half``, averaged over ``a = -along..along``;
    clamped to the image."""
    h, w = image.shape
    n = centres_uv.shape[0]
    m = 2 * half_length_px + 1
    na = 2 * along_px + 1
    out = np.zeros((n, m))
    umax = np.float32(w - 1.001)
    vmax = np.float32(h - 1.001)
    zero = np.float32(0.0)
    for k in range(n):
        cu = np.float32(centres_uv[k, 0])
        cv = np.float32(centres_uv[k, 1])
        nu = np.float32(normals_uv[k, 0])
        nv = np.float32(normals_uv[k, 1])
        tu = -nv
        tv = nu
        for j in range(m):
            s = np.float32(j - half_length_px)
            acc = 0.0
            for ia in range(na):
                a = np.float32(ia - along_px)
                u = cu + s * nu + a * tu
                v = cv + s * nv + a * tv
                u = min(max(u, zero), umax)
                v = min(max(v, zero), vmax)
                u0 = int(u)
                v0 = int(v)
                # float32 position minus integer index: float64, as numpy promotes it
                fu = float(u) - u0
                fv = float(v) - v0
                i00 = float(image[v0, u0])
                i01 = float(image[v0, u0 + 1])
                i10 = float(image[v0 + 1, u0])
                i11 = float(image[v0 + 1, u0 + 1])
                acc += (i00 + (i01 - i00) * fu) * (1.0 - fv) + (i10 + (i11 - i10) * fu) * fv
            out[k, j] = acc / na
    return out


@numba.njit(cache=True, nogil=True)
def profile_derivatives(profiles: NDArray[np.float64], k1: NDArray[np.float64],
                        k2: NDArray[np.float64], lo: int, hi: int
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    # pragma: no cover - compiled
    """Correlations (n, hi - lo + 1) of each profile row with the kernels ``k1``, ``k2``
    (length 2 r + 1) centred on the columns ``lo..hi``."""
    n = profiles.shape[0]
    r = (k1.shape[0] - 1) // 2
    K = hi - lo + 1
    d1 = np.zeros((n, K))
    d2 = np.zeros((n, K))
    for i in range(n):
        for c in range(K):
            s1 = 0.0
            s2 = 0.0
            base = lo + c - r
            for t in range(2 * r + 1):
                p = profiles[i, base + t]
                s1 += p * k1[t]
                s2 += p * k2[t]
            d1[i, c] = s1
            d2[i, c] = s2
    return d1, d2


def warm_up() -> None:
    """Compile or load the kernels now (a few ms from the on-disk cache)."""
    img = np.zeros((8, 8), np.uint8)
    prof = sample_profiles(img, np.full((1, 2), 4.0), np.array([[1.0, 0.0]]), 2, 1)
    k = np.ones(3) / 3
    d1, d2 = profile_derivatives(prof, k, k, 1, 3)
    abs_peaks(d2)
    ridge_peaks(d1, d2, True)


@numba.njit(cache=True, nogil=True)
def abs_peaks(d2: NDArray[np.float64]) -> NDArray[np.float64]:  # pragma: no cover
    """Per row of ``d2`` (n, K), the value of largest magnitude (the first one on ties)."""
    n, K = d2.shape
    out = np.zeros(n)
    for i in range(n):
        best = 0
        for c in range(1, K):
            if abs(d2[i, c]) > abs(d2[i, best]):
                best = c
        out[i] = d2[i, best]
    return out


@numba.njit(cache=True, nogil=True)
def ridge_peaks(d1: NDArray[np.float64], d2: NDArray[np.float64], dark: bool
                ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
                           NDArray[np.bool_]]:  # pragma: no cover - compiled
    """The peak search of :func:`cdpr_perception.cable_tangent.locate_ridge_1d` on the
    derivative rows ``d1``, ``d2`` (n, K): per row the column ``j2`` (n,) of the largest
    polarity-signed second derivative moved by one sample when the Newton step ``t = -d1/d2``
    exceeds half a sample, the step ``t2`` there (nan where ``d2`` is 0), the signed strength
    and whether ``|t2| <= 0.6`` with a positive strength."""
    n, K = d1.shape
    sgn = 1.0 if dark else -1.0
    j2 = np.zeros(n, np.int64)
    t2 = np.zeros(n)
    strength = np.zeros(n)
    ok = np.zeros(n, np.bool_)
    for i in range(n):
        j = 0
        for c in range(1, K):
            if sgn * d2[i, c] > sgn * d2[i, j]:
                j = c
        t = -d1[i, j] / d2[i, j] if d2[i, j] != 0 else np.nan
        step = 1 if t > 0.5 else (-1 if t < -0.5 else 0)
        jj = min(max(j + step, 0), K - 1)
        tt = -d1[i, jj] / d2[i, jj] if d2[i, jj] != 0 else np.nan
        s = sgn * d2[i, jj]
        j2[i] = jj
        t2[i] = tt
        strength[i] = s
        ok[i] = np.isfinite(tt) and abs(tt) <= 0.6 and s > 0
    return j2, t2, strength, ok
