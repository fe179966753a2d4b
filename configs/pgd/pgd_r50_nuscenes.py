# The PGD-style proposal detector on nuScenes: the model of _base_/pgd_r50.py on 256x704 images
# with the shared nuScenes data pipeline less its lidar depth targets (PGD does not use them), the
# paper's AdamW schedule (24 epochs) and the runtime.
_base_ = ['./_base_/pgd_r50.py', '../_base_/datasets/nuscenes.py',
          '../_base_/schedules/adamw_24e.py', '../_base_/default_runtime.py']

# PGD reads no depth targets: its loader does not project the lidar into the images (the
# nuScenes base pipeline without PointsToDepthTargets). DORT on PGD trains a depth net on them and
# restores the base pipeline (../dort/dort_pgd_r50_nuscenes.py).
pgd_train_pipeline = [
    dict(type='LoadMultiViewImages'),
    dict(type='LoadAnnotations3D', classes={{_base_.class_names}}),
    dict(type='ImageAug3D', final_dim={{_base_.final_dim}}, resize_lim=(0.386, 0.55), bot_pct_lim=(0.0, 0.0),
         rot_lim=(-5.4, 5.4), rand_flip=True, is_train=True),
    dict(type='BEVAug3D', rot_lim=(-22.5, 22.5), scale_lim=(0.95, 1.05), flip_dx_ratio=0.5,
         flip_dy_ratio=0.5, is_train=True),
    dict(type='NormalizeMultiViewImages', in_model=True),
    dict(type='PackDetInputs'),
]
train_dataloader = dict(dataset=dict(pipeline=pgd_train_pipeline))
