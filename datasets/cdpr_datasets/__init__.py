"""cdpr_datasets: a synthetic CoGiRo site and the image sets it renders.

What it offers
--------------
- Site presets: ``load_site_preset`` (rig, targets and site geometry of the 12-camera hall);
  ``load_site`` reads a ``site.yaml`` (``SiteFileError`` naming file and field).
- Set generation: ``SetSpec`` and ``make_set`` (a calibration set or a sequence of the paper's
  task, rendered with the sensor noise and the cables' true shape), ``make_demo_sets``.
- ``DatasetWriter`` (the set layout; the reader is ``cdpr_calib.DatasetReader``).

Names are imported on first use, so ``import cdpr_datasets`` stays light.
"""

from typing import TYPE_CHECKING

from cdpr_core.exports import lazy_exports

_EXPORTS = {
    "load_site_preset": "cdpr_datasets.site_presets",
    "load_site": "cdpr_datasets.site_presets",
    "SiteFileError": "cdpr_datasets.site_presets",
    "SetSpec": "cdpr_datasets.make_sets",
    "make_demo_sets": "cdpr_datasets.make_sets",
    "make_set": "cdpr_datasets.make_sets",
    "DatasetWriter": "cdpr_datasets.dataset_io",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from cdpr_datasets.dataset_io import DatasetWriter as DatasetWriter
    from cdpr_datasets.make_sets import SetSpec as SetSpec
    from cdpr_datasets.make_sets import make_demo_sets as make_demo_sets
    from cdpr_datasets.make_sets import make_set as make_set
    from cdpr_datasets.site_presets import SiteFileError as SiteFileError
    from cdpr_datasets.site_presets import load_site as load_site
    from cdpr_datasets.site_presets import load_site_preset as load_site_preset
