# New-format twin of ./bevdepth_r18_synthetic.py (same content; the detector imported as a class).
# The optimizer and schedulers stay names: the runner looks them up in torch.optim by name.
from mmengine.config import read_base

from dort_plugin.models.detectors import BEVDepth

with read_base():
    from .._base_.datasets.synthetic_newfmt import *
    from .._base_.default_runtime import *
    from .._base_.models.bevdepth_r50 import *
    from .._base_.schedules.adamw_24e import *

num_frames = 1
context_channels = 32
xbound = (-40.0, 40.0, 1.0)
ybound = (-40.0, 40.0, 1.0)

model.merge(dict(
    type=BEVDepth,
    num_frames=num_frames,
    img_backbone=dict(depth=18, base_channels=16, out_indices=(1, 2, 3), frozen_stages=-1,
                      init_cfg=None),
    img_neck=dict(in_channels=(32, 64, 128), out_channels=(32, 32, 32), upsample_strides=(0.5, 1, 2)),
    view_transformer=dict(in_channels=96, mid_channels=64, context_channels=context_channels,
                          dbound=(2.0, 42.0, 1.0), xbound=xbound, ybound=ybound, num_depth_blocks=1,
                          with_aspp=False),
    bev_backbone=dict(in_channels=context_channels * num_frames, base_channels=32),
    bev_neck=dict(in_channels=(context_channels * num_frames, 32, 64, 128),
                  out_channels=(32, 32, 32, 32), upsample_strides=(1, 1, 2, 4)),
    bbox_head=dict(in_channels=128,
                   bbox_coder=dict(pc_range=(xbound[0], ybound[0]), voxel_size=(xbound[2], ybound[2]),
                                   post_center_range=(-45.0, -45.0, -10.0, 45.0, 45.0, 10.0),
                                   score_threshold=0.02),
                   post_max_size=300),
    depth_loss_weight=1.0))

train_dataloader.merge(dict(batch_size=2, num_workers=1))
optim_wrapper.optimizer.lr = 2e-3
param_scheduler = [
    dict(type='LinearLR', start_factor=0.01, begin=0, end=50, by_epoch=False),
    dict(type='MultiStepLR', by_epoch=True, milestones=[18, 22], gamma=0.1),
]
