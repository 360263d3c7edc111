"""Errors of a site's description that a set ships, with the truth kept apart.

A real site's ``targets.yaml`` holds *surveyed* poses of the fixed boards (floor boards,
pulley plates): each board's corners measured with a total station, the pose fitted to them.
:class:`SiteErrors` says how wrong that survey is; :func:`surveyed_targets` draws one survey:
every corner of a fixed board is displaced by isotropic Gaussian noise of
``survey_sigma_mm`` and the board pose refitted to the noisy corners (least squares,
:func:`cdpr_calib.gauge.fit_board_pose`), exactly the error model the bundle adjustment's survey
prior assumes (:mod:`cdpr_calib.gauge`). The images are rendered at the true poses; the set
ships the surveyed ones in ``targets.yaml`` and the true ones in ``groundtruth/targets.yaml``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from cdpr_calib.gauge import fit_board_pose
from cdpr_calib.targets import Targets, corner_points_board


@dataclass(frozen=True)
class SiteErrors:
    """Errors of the shipped site description (defaults: none).

    Attributes
    ----------
    survey_sigma_mm : 1-sigma of each surveyed corner of the fixed boards, mm (0: exact).
    state_survey_sigma : write that sigma into the shipped ``targets.yaml``
        (``survey_sigma_mm`` of each fixed board), so the calibration weighs the survey as a
        prior instead of taking it as exact (a board that already states one keeps it).
    board_bow_mm : bow of the carried (hand-held) boards, mm: the plate bends along its
        width as a parabola, this much at the middle towards the printed side
        (:func:`cdpr_datasets.scene.bow_height`); the set ships the flat board.
    """

    survey_sigma_mm: float = 0.0
    state_survey_sigma: bool = True
    board_bow_mm: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.survey_sigma_mm <= 100:
            raise ValueError(f"survey_sigma_mm must be in [0, 100] mm, got {self.survey_sigma_mm}")
        if not -50 <= self.board_bow_mm <= 50:
            raise ValueError(f"board_bow_mm must be in [-50, 50] mm, got {self.board_bow_mm}")

    @property
    def any(self) -> bool:
        """Whether the shipped description differs from the truth."""
        return self.survey_sigma_mm > 0 or self.board_bow_mm != 0

    def bow_m(self, targets: Targets) -> dict[str, float]:
        """Bow (m) of each carried board (the boards neither fixed nor on the platform)."""
        if self.board_bow_mm == 0:
            return {}
        held = {f.board for f in targets.fixed} | {p.board for p in targets.platform}
        return {b.name: 1e-3 * self.board_bow_mm for b in targets.boards if b.name not in held}

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (manifest)."""
        return asdict(self)


SITE_ERROR_PRESETS: dict[str, SiteErrors] = {
    "nominal": SiteErrors(survey_sigma_mm=1.0, board_bow_mm=1.0),
}
"""Site errors of a noise preset (absent: none; ``clean`` and ``ideal`` ship the exact site).
``nominal``: a total-station survey of the board corners, 1 mm; a 1 mm bow of the 1.0 x 0.8 m
hand-held board (``docs/datasets.md``, "Nominal site")."""


def site_errors_for(noise: str) -> SiteErrors:
    """The site errors that go with a noise preset (none for most presets)."""
    return SITE_ERROR_PRESETS.get(noise, SiteErrors())


def surveyed_targets(targets: Targets, errors: SiteErrors, rng: np.random.Generator
                     ) -> Targets:  # fmt: skip
    """``targets`` with the fixed boards' poses as one noisy survey gives them.

    Only the fixed boards change (``targets`` is not modified); ``errors.survey_sigma_mm = 0``
    returns ``targets`` itself.
    """
    if errors.survey_sigma_mm <= 0:
        return targets
    sigma_m = 1e-3 * errors.survey_sigma_mm
    fixed = []
    for fb in targets.fixed:
        p_board = corner_points_board(targets.board(fb.board))
        if fb.survey_corners is not None:
            p_board = p_board[list(fb.survey_corners)]
        T = fb.T_base_board
        p_base = p_board @ T[:3, :3].T + T[:3, 3]
        noisy = p_base + rng.normal(0.0, sigma_m, p_base.shape)
        stated = fb.survey_sigma_mm
        if errors.state_survey_sigma and stated is None:
            stated = errors.survey_sigma_mm
        fixed.append(replace(fb, T_base_board=fit_board_pose(p_board, noisy),
                             survey_sigma_mm=stated))
    return replace(targets, fixed=fixed)
