"""``EMAHook``: an exponential moving average of the trained weights (mmengine's ``EMAHook``).

After every iteration ``ema = (1 - momentum) * ema + momentum * weights`` for each trainable
parameter (buffers such as BatchNorm statistics are taken from the model as they are). A short
training run ends wherever its last few noisy Adam steps left it; the average of its last
~``1 / momentum`` iterates is a steadier model (docs/results.md, "One trunk per attribute
group, and averaging the weights").

Checkpoints hold the averaged weights as ``state_dict``, so everything that loads a checkpoint
(evaluation, a frozen proposal detector inside DORT) uses them, and the raw training weights under
``ema_hook.raw``, from which a resumed run continues exactly.
"""
from __future__ import annotations

import torch

from dort_plugin.registry import HOOKS

from .hooks import Hook


@HOOKS.register_module()
class EMAHook(Hook):
    """Args:
        momentum: weight of the newest weights in each update, in (0, 1].
    """

    def __init__(self, momentum: float = 0.0002):
        if not 0.0 < float(momentum) <= 1.0:
            raise ValueError(f"EMAHook: momentum must be in (0, 1], got {momentum}")
        self.momentum = float(momentum)
        self.ema = None  # name -> averaged tensor of each trainable parameter

    @staticmethod
    def _params(runner) -> dict:
        return {n: p for n, p in runner.model.named_parameters() if p.requires_grad}

    def before_run(self, runner):
        if self.ema is None:  # a resumed run already has its average
            self.ema = {n: p.detach().clone() for n, p in self._params(runner).items()}

    def after_train_iter(self, runner, batch_idx, data_batch=None, outputs=None):
        with torch.no_grad():
            for n, p in self._params(runner).items():
                self.ema[n].lerp_(p.detach(), self.momentum)

    def before_save_checkpoint(self, runner, checkpoint: dict):
        if self.ema is None:
            return
        weights = checkpoint["state_dict"]
        checkpoint["ema_hook"] = dict(momentum=self.momentum, raw={n: weights[n] for n in self.ema})
        checkpoint["state_dict"] = {**weights, **{n: t.clone() for n, t in self.ema.items()}}

    def after_load_checkpoint(self, runner, checkpoint: dict):
        """On resume: the average from ``state_dict``, the model back to the raw weights."""
        if "ema_hook" not in checkpoint:
            raise KeyError("EMAHook: the checkpoint to resume has no 'ema_hook' entry (it was saved "
                           "without EMAHook); resume it without the hook or start a new run")
        params = self._params(runner)
        self.ema = {n: checkpoint["state_dict"][n].detach().clone().to(p.device) for n, p in params.items()}
        with torch.no_grad():
            for n, p in params.items():
                p.copy_(checkpoint["ema_hook"]["raw"][n])
