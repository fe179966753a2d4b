"""Network parts and detectors; importing the package registers them in ``MODELS``."""
from . import (  # noqa: F401
    backbones,
    coders,
    dense_heads,
    detectors,
    losses,
    necks,
    refine_heads,
    roi_extractors,
    task_utils,
    view_transformers,
)
