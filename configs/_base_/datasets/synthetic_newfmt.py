# New-format (mmengine "pure Python") twin of ./synthetic.py: the same content, with the transforms
# imported as classes (lazily: loading the config imports nothing; building resolves them).
from mmengine.config import read_base

from dort_plugin.datasets.transforms import (
    BEVAug3D,
    ImageAug3D,
    LoadAnnotations3D,
    LoadMultiViewImages,
    NormalizeMultiViewImages,
    PackDetInputs,
    PointsToDepthTargets,
)

with read_base():
    from .nuscenes import *

data_root = 'data/synthetic'
final_dim = (224, 400)

# Training keeps the decoded images in memory (see ./synthetic.py).
train_pipeline = [
    dict(type=LoadMultiViewImages, cache_mb=2048),
    dict(type=LoadAnnotations3D, classes=class_names),
    dict(type=ImageAug3D, final_dim=final_dim, resize_lim=(0.88, 1.25), bot_pct_lim=(0.0, 0.0),
         rot_lim=(-5.4, 5.4), rand_flip=True, is_train=True),
    dict(type=BEVAug3D, rot_lim=(-22.5, 22.5), scale_lim=(0.95, 1.05), flip_dx_ratio=0.5,
         flip_dy_ratio=0.5, is_train=True),
    dict(type=PointsToDepthTargets, downsample=16, num_frames=1),  # as in ./nuscenes.py
    dict(type=NormalizeMultiViewImages, in_model=True),
    dict(type=PackDetInputs),
]
test_pipeline = [
    dict(type=LoadMultiViewImages),
    dict(type=ImageAug3D, final_dim=final_dim, is_train=False),
    dict(type=NormalizeMultiViewImages, in_model=True),
    dict(type=PackDetInputs),
]

# No automatic merge in this format: a base dict is changed in place (merge() recurses into
# dicts and honours _delete_, like a classic child config).
train_dataloader.merge(dict(
    batch_size=4, num_workers=0,
    sampler=dict(_delete_=True, type='DefaultSampler', shuffle=True),
    dataset=dict(root=data_root, pipeline=train_pipeline)))
val_dataloader.merge(dict(
    batch_size=1, num_workers=0,
    dataset=dict(root=data_root, pipeline=test_pipeline)))
test_dataloader = val_dataloader
