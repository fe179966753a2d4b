# Exercises the new format: read_base() with `*` and named imports (with `as`), lazy imports of
# classes and of attributes of modules, base dicts changed by attribute assignment and merge()
# (with _delete_), base variables used in expressions; mmengine.Config gives the same content.
from mmengine.config import read_base
from mmengine.dataset import DefaultSampler as Sampler

with read_base():
    from ._base_.detector import *
    from ._base_.runtime import optim_wrapper, seed as base_seed

model.backbone.depth = 18
model.merge(dict(neck=dict(channels=[32, 64]), head=dict(type='Head', num_classes=10),
                 backbone=dict(norm_cfg=dict(_delete_=True, type='GN', num_groups=8))))
optim_wrapper.optimizer.lr = optim_wrapper.optimizer.lr * 2
train_dataloader = dict(batch_size=2, sampler=dict(type=Sampler, shuffle=True),
                        dataset=dict(type='Dataset', pipeline=[dict(type='Load')] * 2))
seed = base_seed + 1
stages = backbone['out_indices'] + (4,)
