import torch.nn as nn
from mmengine.config import read_base

with read_base():
    from .models.resnet import *

model = dict(type='Detector', backbone=backbone, neck=dict(type='FPN', act=dict(type=nn.ReLU),
                                                           channels=[64, 128]))
