# New-format twin of ./bevdepth_r18_2key_synthetic.py (current + 1 past keyframe).
from mmengine.config import read_base

with read_base():
    from .bevdepth_r18_synthetic_newfmt import *

num_frames = 2
model.num_frames = num_frames
model.bev_backbone.in_channels = context_channels * num_frames
model.bev_neck.in_channels = (context_channels * num_frames, 32, 64, 128)
train_dataloader.dataset.num_frames = num_frames
val_dataloader.dataset.num_frames = num_frames
test_dataloader = val_dataloader
