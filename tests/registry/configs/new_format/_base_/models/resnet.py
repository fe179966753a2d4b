# A new-format base of a base: imported classes become dotted paths, nothing is imported.
from torch.nn import BatchNorm2d

backbone = dict(type='ResNet', depth=50, norm_cfg=dict(type=BatchNorm2d, eps=1e-5),
                out_indices=(1, 2, 3))
