"""cdpr_core: the bottom layer every cdpr package builds on; it imports no other ``cdpr_*``
package.

What it offers
--------------
- ``cdpr_core.geometry``: SO(3)/SE(3) on 4x4 matrices with scipy's ``Rotation``: ``skew``,
  the base-frame twist motion ``move_by_twist`` and retraction ``retract_base``, the pose
  errors ``pose_error_base`` and ``rotation_translation_error``, covariance transport between
  GTSAM's body chart and the base frame (``cov_base_from_body`` ...), and ``look_at``.
- ``cdpr_core.types``: the array types (``FloatArray``, ``IntArray`` ...).
- ``cdpr_core.atomic_io``: files that appear complete or not at all.
- ``cdpr_core.yaml_io``: YAML reading whose errors name the file, and atomic YAML writing.
- ``cdpr_core.progress``: the progress bar of long loops.
- ``cdpr_core.exports``: lazy package-level names for the packages above this one.

Example
-------
>>> import numpy as np
>>> from cdpr_core import look_at, pose_error_base, retract_base
>>> T = look_at([5.0, 0.0, 2.0], [0.0, 0.0, 2.0])
>>> xi = np.array([0.0, 0.0, 0.1, 0.01, 0.0, 0.0])  # (dtheta [rad], dt [m]), base frame
>>> bool(np.allclose(pose_error_base(T, retract_base(T, xi)), xi))
True
"""

from cdpr_core.atomic_io import (
    atomic_path,
    save_figure_atomic,
    write_bytes_atomic,
    write_text_atomic,
)
from cdpr_core.geometry import (
    cov_base_from_body,
    cov_base_from_inverse_body,
    cov_body_from_base,
    look_at,
    move_by_twist,
    pose_error_base,
    retract_base,
    rotation_angle,
    rotation_translation_error,
    skew,
)
from cdpr_core.progress import progress_bar
from cdpr_core.types import BoolArray, FloatArray, ImageU8, IntArray
from cdpr_core.yaml_io import load_yaml_file, parse_yaml_text, top_level_mapping, write_yaml_atomic

__all__ = [
    "BoolArray",
    "FloatArray",
    "ImageU8",
    "IntArray",
    "atomic_path",
    "cov_base_from_body",
    "cov_base_from_inverse_body",
    "cov_body_from_base",
    "load_yaml_file",
    "look_at",
    "move_by_twist",
    "parse_yaml_text",
    "pose_error_base",
    "progress_bar",
    "retract_base",
    "rotation_angle",
    "rotation_translation_error",
    "save_figure_atomic",
    "skew",
    "top_level_mapping",
    "write_bytes_atomic",
    "write_text_atomic",
    "write_yaml_atomic",
]
