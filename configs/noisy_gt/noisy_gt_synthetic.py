# Noisy ground truth as a proposal detector (NoisyGTProposals) on the synthetic dataset, with
# errors of the size a monocular detector makes: 0.5 m + 5 % of the distance along the camera
# ray, 0.2 m in BEV, 5 % in size, 0.1 rad in yaw, 0.5 m/s in velocity, 10 % of the objects missed
# and 0.1 false boxes per object. It has nothing to train (a dummy parameter only): evaluate it
# with `dort test`.
#
# It perturbs the ground truth, so the test pipeline loads the annotations too
# (LoadAnnotations3D, which must come before any BEV augmentation).
_base_ = ['../_base_/datasets/synthetic.py', '../_base_/default_runtime.py']

test_pipeline = [
    dict(type='LoadMultiViewImages'),
    # min_points=1: boxes without lidar points are not evaluated (devkit), so none are proposed.
    dict(type='LoadAnnotations3D', classes={{_base_.class_names}}, min_points=1),
    dict(type='ImageAug3D', final_dim={{_base_.final_dim}}, is_train=False),
    dict(type='NormalizeMultiViewImages', in_model=True),
    dict(type='PackDetInputs'),
]
val_dataloader = dict(dataset=dict(pipeline=test_pipeline))
test_dataloader = val_dataloader

model = dict(
    type='NoisyGTProposals',
    center_std=0.2, depth_std=0.5, depth_rel_std=0.05, size_std=0.05, yaw_std=0.1,
    velocity_std=0.5, drop_rate=0.1, false_rate=0.1, false_range=(-51.2, -51.2, 51.2, 51.2),
    false_score_range=(0.05, 0.3), max_score=0.95, seed=0)
