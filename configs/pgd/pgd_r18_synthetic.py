# PGD-style detector small enough to train on CPU on the synthetic dataset: the model of
# _base_/pgd_r50.py scaled down. Images 224x400 (the generator's default), ResNet-18 at 1/4 width
# from scratch, one 1/16 map (14x25, 96 channels), 64-channel towers, depth bins of 5 m over
# 0-60 m.
# Tuned for learning speed on a CPU budget (hyper-parameters chosen on the val split with short
# probes of benchmarks/bench_detector_learning.py; no test set exists): batch 2 with one loader
# worker, AdamW lr 2e-3 (from scratch, no ImageNet weights) after a 50-iteration linear warm-up,
# a low test score threshold and more boxes kept (mAP rewards them).
# Set the epoch count with --cfg-options train_cfg.max_epochs=N, or stop at a wall-clock budget
# with train_cfg.max_minutes=M.
_base_ = ['./_base_/pgd_r50.py', '../_base_/datasets/synthetic.py',
          '../_base_/schedules/adamw_24e.py', '../_base_/default_runtime.py']

model = dict(
    backbone=dict(depth=18, base_channels=16, out_indices=(1, 2, 3), frozen_stages=-1,
                  norm_eval=False, init_cfg=None),
    neck=dict(in_channels=(32, 64, 128), out_channels=(32, 32, 32), upsample_strides=(0.5, 1, 2)),
    bbox_head=dict(in_channels=96, feat_channels=64, norm_groups=16,
                   bbox_coder=dict(depth_bins=(0.0, 60.0, 5.0)),
                   test_cfg=dict(nms_pre=200, score_thr=0.02, nms_thr=0.5, max_num=300)),
)

# PGD reads no depth targets: its loader does not project the lidar into the images (the
# synthetic base pipeline without PointsToDepthTargets; an iteration 0.270 -> 0.254 s on 2 cores,
# docs/results.md). DORT on PGD trains a depth net on them and restores the base pipeline.
pgd_train_pipeline = [
    dict(type='LoadMultiViewImages', cache_mb=2048),  # as the base's train pipeline
    dict(type='LoadAnnotations3D', classes={{_base_.class_names}}),
    dict(type='ImageAug3D', final_dim={{_base_.final_dim}}, resize_lim=(0.88, 1.25), bot_pct_lim=(0.0, 0.0),
         rot_lim=(-5.4, 5.4), rand_flip=True, is_train=True),
    dict(type='BEVAug3D', rot_lim=(-22.5, 22.5), scale_lim=(0.95, 1.05), flip_dx_ratio=0.5,
         flip_dy_ratio=0.5, is_train=True),
    dict(type='NormalizeMultiViewImages', in_model=True),
    dict(type='PackDetInputs'),
]
# One loader worker prepares the next batch (~0.05 s) while the main process trains.
train_dataloader = dict(batch_size=2, num_workers=1, dataset=dict(pipeline=pgd_train_pipeline))
optim_wrapper = dict(optimizer=dict(lr=2e-3))
param_scheduler = [
    dict(type='LinearLR', start_factor=0.01, begin=0, end=50, by_epoch=False),
    dict(type='MultiStepLR', by_epoch=True, milestones=[18, 22], gamma=0.1),
]
