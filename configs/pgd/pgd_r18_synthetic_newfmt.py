# New-format twin of ./pgd_r18_synthetic.py (same content; the detector imported as a class).
from mmengine.config import read_base

from dort_plugin.datasets.transforms import (
    BEVAug3D,
    ImageAug3D,
    LoadAnnotations3D,
    LoadMultiViewImages,
    NormalizeMultiViewImages,
    PackDetInputs,
)
from dort_plugin.models.detectors import PGD

with read_base():
    from .._base_.datasets.synthetic_newfmt import *
    from .._base_.default_runtime import *
    from .._base_.schedules.adamw_24e import *
    from ._base_.pgd_r50 import *

model.merge(dict(
    type=PGD,
    backbone=dict(depth=18, base_channels=16, out_indices=(1, 2, 3), frozen_stages=-1,
                  norm_eval=False, init_cfg=None),
    neck=dict(in_channels=(32, 64, 128), out_channels=(32, 32, 32), upsample_strides=(0.5, 1, 2)),
    bbox_head=dict(in_channels=96, feat_channels=64, norm_groups=16,
                   bbox_coder=dict(depth_bins=(0.0, 60.0, 5.0)),
                   test_cfg=dict(nms_pre=200, score_thr=0.02, nms_thr=0.5, max_num=300)),
))

# PGD reads no depth targets (see ./pgd_r18_synthetic.py); DORT on PGD restores them.
pgd_train_pipeline = [
    dict(type=LoadMultiViewImages, cache_mb=2048),  # as the base's train pipeline
    dict(type=LoadAnnotations3D, classes=class_names),
    dict(type=ImageAug3D, final_dim=final_dim, resize_lim=(0.88, 1.25), bot_pct_lim=(0.0, 0.0),
         rot_lim=(-5.4, 5.4), rand_flip=True, is_train=True),
    dict(type=BEVAug3D, rot_lim=(-22.5, 22.5), scale_lim=(0.95, 1.05), flip_dx_ratio=0.5,
         flip_dy_ratio=0.5, is_train=True),
    dict(type=NormalizeMultiViewImages, in_model=True),
    dict(type=PackDetInputs),
]
train_dataloader.merge(dict(batch_size=2, num_workers=1, dataset=dict(pipeline=pgd_train_pipeline)))
optim_wrapper.optimizer.lr = 2e-3
param_scheduler = [
    dict(type='LinearLR', start_factor=0.01, begin=0, end=50, by_epoch=False),
    dict(type='MultiStepLR', by_epoch=True, milestones=[18, 22], gamma=0.1),
]
