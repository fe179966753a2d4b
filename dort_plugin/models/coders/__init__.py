"""Box coders (registered in ``TASK_UTILS``): boxes <-> a head's regression targets."""
from .box_residual_coder import BoxResidualCoder
from .centerpoint_bbox_coder import CODE_LAYOUT, CenterPointBBoxCoder
from .pgd_coder import PGDBBoxCoder

__all__ = ["BoxResidualCoder", "CODE_LAYOUT", "CenterPointBBoxCoder", "PGDBBoxCoder"]
