"""Array types shared by every cdpr package.

``FloatArray`` is the type of every float array of the project (poses (4, 4), points (n, 3),
covariances (6, 6) ...); the shapes and frames are stated where each array is used.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
"""An array of float64 (shape stated by the function that takes or returns it)."""

IntArray = NDArray[np.int64]
"""An array of int64 (indices, ids)."""

BoolArray = NDArray[np.bool_]
"""An array of booleans (masks)."""

ImageU8 = NDArray[np.uint8]
"""An 8-bit image, (h, w) grey or (h, w, 3) BGR."""

__all__ = ["BoolArray", "FloatArray", "ImageU8", "IntArray"]
