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
- ``cdpr_core.validation``: the file formats as pydantic models: ``validate_document``
  (errors ``<file>: <field path>: <message>`` in the format's error class), ``StrictModel``,
  ``finite_array``.
- ``cdpr_core.progress``: the progress bar of long loops.
- ``cdpr_core.exports``: lazy package-level names (this package's own too: ``import
  cdpr_core`` loads nothing until a name is used).

Example
-------
>>> import numpy as np
>>> from cdpr_core import look_at, pose_error_base, retract_base
>>> T = look_at([5.0, 0.0, 2.0], [0.0, 0.0, 2.0])
>>> xi = np.array([0.0, 0.0, 0.1, 0.01, 0.0, 0.0])  # (dtheta [rad], dt [m]), base frame
>>> bool(np.allclose(pose_error_base(T, retract_base(T, xi)), xi))
True
"""

from typing import TYPE_CHECKING

from cdpr_core.exports import lazy_exports

_EXPORTS = {
    "atomic_path": "cdpr_core.atomic_io",
    "save_figure_atomic": "cdpr_core.atomic_io",
    "write_bytes_atomic": "cdpr_core.atomic_io",
    "write_text_atomic": "cdpr_core.atomic_io",
    "cov_base_from_body": "cdpr_core.geometry",
    "cov_base_from_inverse_body": "cdpr_core.geometry",
    "cov_body_from_base": "cdpr_core.geometry",
    "look_at": "cdpr_core.geometry",
    "move_by_twist": "cdpr_core.geometry",
    "pose_error_base": "cdpr_core.geometry",
    "retract_base": "cdpr_core.geometry",
    "rotation_angle": "cdpr_core.geometry",
    "rotation_translation_error": "cdpr_core.geometry",
    "skew": "cdpr_core.geometry",
    "progress_bar": "cdpr_core.progress",
    "BoolArray": "cdpr_core.types",
    "FloatArray": "cdpr_core.types",
    "ImageU8": "cdpr_core.types",
    "IntArray": "cdpr_core.types",
    "StrictModel": "cdpr_core.validation",
    "finite_array": "cdpr_core.validation",
    "validate_document": "cdpr_core.validation",
    "load_yaml_file": "cdpr_core.yaml_io",
    "parse_yaml_text": "cdpr_core.yaml_io",
    "top_level_mapping": "cdpr_core.yaml_io",
    "write_yaml_atomic": "cdpr_core.yaml_io",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from cdpr_core.atomic_io import atomic_path as atomic_path
    from cdpr_core.atomic_io import save_figure_atomic as save_figure_atomic
    from cdpr_core.atomic_io import write_bytes_atomic as write_bytes_atomic
    from cdpr_core.atomic_io import write_text_atomic as write_text_atomic
    from cdpr_core.geometry import cov_base_from_body as cov_base_from_body
    from cdpr_core.geometry import cov_base_from_inverse_body as cov_base_from_inverse_body
    from cdpr_core.geometry import cov_body_from_base as cov_body_from_base
    from cdpr_core.geometry import look_at as look_at
    from cdpr_core.geometry import move_by_twist as move_by_twist
    from cdpr_core.geometry import pose_error_base as pose_error_base
    from cdpr_core.geometry import retract_base as retract_base
    from cdpr_core.geometry import rotation_angle as rotation_angle
    from cdpr_core.geometry import rotation_translation_error as rotation_translation_error
    from cdpr_core.geometry import skew as skew
    from cdpr_core.progress import progress_bar as progress_bar
    from cdpr_core.types import BoolArray as BoolArray
    from cdpr_core.types import FloatArray as FloatArray
    from cdpr_core.types import ImageU8 as ImageU8
    from cdpr_core.types import IntArray as IntArray
    from cdpr_core.validation import StrictModel as StrictModel
    from cdpr_core.validation import finite_array as finite_array
    from cdpr_core.validation import validate_document as validate_document
    from cdpr_core.yaml_io import load_yaml_file as load_yaml_file
    from cdpr_core.yaml_io import parse_yaml_text as parse_yaml_text
    from cdpr_core.yaml_io import top_level_mapping as top_level_mapping
    from cdpr_core.yaml_io import write_yaml_atomic as write_yaml_atomic
