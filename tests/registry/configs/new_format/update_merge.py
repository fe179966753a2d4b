# update() and merge() of base dicts inside a new-format file, as mmdet3d's configs use them:
# update() merges nested dicts, merge(dict(_delete_=True, ...)) replaces a whole base value, and a
# dict merged over a scalar replaces it.
from mmengine.config import read_base

with read_base():
    from ._base_.runtime import *
    from ._base_.detector import model

optim_wrapper.update(dict(optimizer=dict(lr=0.5), clip_grad=dict(max_norm=10)))
default_hooks.merge(dict(_delete_=True, timer=dict(interval=1)))
model.merge(dict(backbone=dict(depth=dict(value=34))))
