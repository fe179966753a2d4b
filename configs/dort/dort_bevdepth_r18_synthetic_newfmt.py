# New-format twin of ./dort_bevdepth_r18_synthetic.py (its comments explain the choices): DORT
# wrapping the 2-keyframe BEVDepth; the base's `model` is simply the proposal detector here.
from mmengine.config import read_base

from dort_plugin.engine.ema import EMAHook
from dort_plugin.models.detectors import DORT
from dort_plugin.models.task_utils import NearestCenterAssigner

with read_base():
    from ..bevdepth.bevdepth_r18_2key_synthetic_newfmt import *
    from ._base_.refinement import *  # roi_extractor, synthetic_refine_head, noisy_gt

model = dict(
    type=DORT,
    proposal_detector=model,
    roi_extractor=roi_extractor,
    refine_head=synthetic_refine_head,
    num_iters=3,
    freeze_proposal_detector=True,
    proposal_source='detector',
    noisy_gt=noisy_gt,
    max_proposals=50,
    assigner=dict(type=NearestCenterAssigner, max_distance=2.0),
    proposal_checkpoint=None)

custom_hooks = [dict(type=EMAHook, momentum=0.02)]
