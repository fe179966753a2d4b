# BEVDepth-style proposal detector, small enough to train on CPU on the synthetic dataset: the
# paper's model (_base_/models/bevdepth_r50.py) scaled down. Images 224x400 (the generator's default),
# ResNet-18 at 1/4 width from scratch, features at 1/16 (14x25), depth bins 2-42 m at 1 m (40),
# BEV grid +-40 m at 1 m (80x80: the synthetic objects lie within about +-40 m), 32 context
# channels.
# Tuned for learning speed on a CPU budget (hyper-parameters chosen on the val split with short
# probes of benchmarks/bench_detector_learning.py; no test set exists): batch 2 with one loader
# worker, AdamW lr 2e-3 (from scratch, no ImageNet weights) after a 50-iteration linear warm-up,
# depth loss weight 1, a low test score threshold (mAP rewards more boxes).
# Set the epoch count with --cfg-options train_cfg.max_epochs=N, or stop at a wall-clock budget
# with train_cfg.max_minutes=M.
_base_ = ['../_base_/models/bevdepth_r50.py', '../_base_/datasets/synthetic.py',
          '../_base_/schedules/adamw_24e.py', '../_base_/default_runtime.py']

num_frames = 1
context_channels = 32
xbound = (-40.0, 40.0, 1.0)
ybound = (-40.0, 40.0, 1.0)

model = dict(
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
    depth_loss_weight=1.0)

# One loader worker prepares the next batch (~0.2 s) while the main process trains.
train_dataloader = dict(batch_size=2, num_workers=1)
optim_wrapper = dict(optimizer=dict(lr=2e-3))
param_scheduler = [
    dict(type='LinearLR', start_factor=0.01, begin=0, end=50, by_epoch=False),
    dict(type='MultiStepLR', by_epoch=True, milestones=[18, 22], gamma=0.1),
]
