# The synthetic multi-camera dataset (nuScenes v1.0 layout, official train/val scene names) at its
# default 224x400 images, for CPU training and the tests. Make it and cache its infos with
#   dort synth --out data/synthetic --scenes 10 --seed 0
#   dort create-infos --root data/synthetic --version v1.0-trainval
# Same pipeline as the nuScenes config, with the resize range scaled to keep BEVDepth's ratios
# around the test resize (1.0 here, 0.44 there); uniform sampling (every scene holds all classes).
_base_ = ['./nuscenes.py']

data_root = 'data/synthetic'
final_dim = (224, 400)

# Training keeps the decoded images in memory (the 8 training scenes of a 10-scene set: about 0.26 GB;
# 32 scenes: about 1 GB), so only the first epoch reads and decodes them.
train_pipeline = [
    dict(type='LoadMultiViewImages', cache_mb=2048),
    dict(type='LoadAnnotations3D', classes={{_base_.class_names}}),
    dict(type='ImageAug3D', final_dim=final_dim, resize_lim=(0.88, 1.25), bot_pct_lim=(0.0, 0.0),
         rot_lim=(-5.4, 5.4), rand_flip=True, is_train=True),
    dict(type='BEVAug3D', rot_lim=(-22.5, 22.5), scale_lim=(0.95, 1.05), flip_dx_ratio=0.5,
         flip_dy_ratio=0.5, is_train=True),
    dict(type='PointsToDepthTargets', downsample=16, num_frames=1),  # as in ./nuscenes.py
    dict(type='NormalizeMultiViewImages', in_model=True),
    dict(type='PackDetInputs'),
]
test_pipeline = [
    dict(type='LoadMultiViewImages'),
    dict(type='ImageAug3D', final_dim=final_dim, is_train=False),
    dict(type='NormalizeMultiViewImages', in_model=True),
    dict(type='PackDetInputs'),
]

train_dataloader = dict(
    batch_size=4, num_workers=0,
    sampler=dict(_delete_=True, type='DefaultSampler', shuffle=True),
    dataset=dict(root=data_root, pipeline=train_pipeline))
val_dataloader = dict(
    batch_size=1, num_workers=0,
    dataset=dict(root=data_root, pipeline=test_pipeline))
test_dataloader = val_dataloader
