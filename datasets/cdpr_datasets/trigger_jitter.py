"""Per-camera, per-frame trigger jitter of a synthetic set, with its exact truth.

A camera triggered for frame ``k`` (time stamp ``t_k``) starts its exposure a little late
or early, by a different random amount every time: its image of frame ``k`` is taken at

    t_k + dt_c + j_{c,k},    j_{c,k} ~ N(0, sigma^2),

with ``dt_c`` the camera's constant time offset (:attr:`cdpr_datasets.make_sets.SetSpec.
camera_time_offset_s`) and ``j_{c,k}`` its jitter. The draws are seeded by ``(seed, frame,
camera index)`` (:func:`capture_jitter_s`), so they do not depend on which cameras a set
renders or how its frames are split into render tasks. What moves between ``t_k`` and the
capture is what the jitter changes: the carried board of a calibration set recorded while
it moves (``--wand-fps``), the platform and its cables along a sequence's task. The set's
truth files keep the poses at ``t_k``; ``sync_truth.yaml`` lists every ``j_{c,k}``
(:func:`jitter_table`).
"""

from __future__ import annotations

import numpy as np

JITTER_STREAM = 0x717
"""Sub-stream of the set's seed the jitter is drawn from."""


def capture_jitter_s(seed: int, frame_id: int, camera_index: int, sigma_s: float) -> float:
    """Trigger jitter ``j`` [s] of camera ``camera_index``'s image of frame ``frame_id``:
    one draw of ``N(0, sigma_s^2)`` seeded by ``(seed, JITTER_STREAM, frame, camera)``
    (0 when ``sigma_s`` is 0)."""
    if sigma_s <= 0.0:
        return 0.0
    rng = np.random.default_rng([seed, JITTER_STREAM, frame_id, camera_index])
    return float(rng.normal(0.0, sigma_s))


def jitter_table(frame_ids: list[int], cameras: list[str], cam_index: dict[str, int],
                 seed: int, sigma_s: float) -> dict[str, list[float]]:  # fmt: skip
    """Per camera, its jitter [s] in each frame of ``frame_ids`` (in that order): the table
    ``sync_truth.yaml`` ships."""
    return {c: [capture_jitter_s(seed, f, cam_index[c], sigma_s) for f in frame_ids]
            for c in cameras}  # fmt: skip


def validate_jitter_s(sigma_s: float) -> None:
    """Raise ValueError unless ``0 <= sigma_s <= 20 ms`` (beyond that a camera would miss
    frames at the sequences' 10 Hz, not jitter)."""
    if not 0.0 <= sigma_s <= 0.02:
        raise ValueError(f"--trigger-jitter-ms must be in [0, 20] ms, got {1e3 * sigma_s:g} ms")


__all__ = ["JITTER_STREAM", "capture_jitter_s", "jitter_table", "validate_jitter_s"]
