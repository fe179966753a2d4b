# New-format twin of ./dort_pgd_r18_synthetic.py: DORT on PGD proposals, with its own
# LSSViewTransformer lifting PGD's image features (PGD has no frustum).
from mmengine.config import read_base

from dort_plugin.engine.ema import EMAHook
from dort_plugin.models.detectors import DORT
from dort_plugin.models.task_utils import NearestCenterAssigner
from dort_plugin.models.view_transformers import LSSViewTransformer

with read_base():
    from ..pgd.pgd_r18_synthetic_newfmt import *
    from ._base_.refinement import *  # roi_extractor, synthetic_refine_head, noisy_gt

num_frames = 2
model = dict(
    type=DORT,
    proposal_detector=model,
    view_transformer=dict(type=LSSViewTransformer, in_channels=96, mid_channels=64,
                          context_channels=32, dbound=(2.0, 42.0, 1.0), stride=16,
                          num_depth_blocks=1, with_aspp=False),
    roi_extractor=roi_extractor,
    refine_head=synthetic_refine_head,
    num_iters=3,
    freeze_proposal_detector=True,
    proposal_source='detector',
    noisy_gt=noisy_gt,
    max_proposals=50,
    assigner=dict(type=NearestCenterAssigner, max_distance=2.0),
    depth_loss_weight=3.0,
    proposal_checkpoint=None)
custom_hooks = [dict(type=EMAHook, momentum=0.02)]
train_dataloader.dataset.num_frames = num_frames
train_dataloader.dataset.pipeline = train_pipeline  # with the depth targets PGD's own drops
val_dataloader.dataset.num_frames = num_frames
test_dataloader = val_dataloader
