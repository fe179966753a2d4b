import torch.optim
from collections import OrderedDict

optim_wrapper = dict(optimizer=dict(type=torch.optim.AdamW, lr=1e-3, weight_decay=0.01))
default_hooks = dict(type=OrderedDict, logger=dict(interval=10), checkpoint=dict(interval=1))
seed = 0
