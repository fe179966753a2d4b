"""A toy regression task registered for engine tests (imported through ``custom_imports``)."""
import numpy as np
import torch
from torch import nn

from dort_plugin.engine.hooks import Hook
from dort_plugin.models.base_detector import BaseDetector
from dort_plugin.registry import DATASETS, HOOKS, MODELS


@DATASETS.register_module(force=True)
class ToyRegressionDataset(torch.utils.data.Dataset):
    """``y = x @ w_true`` with augmentation noise drawn from numpy's global generator."""

    def __init__(self, num_samples=12, dim=4, noise=0.1):
        rng = np.random.default_rng(0)
        self.x = rng.normal(size=(num_samples, dim)).astype(np.float32)
        self.y = (self.x @ np.arange(1, dim + 1, dtype=np.float32)).astype(np.float32)
        self.noise = noise

    def __len__(self):
        return len(self.x)

    def __getitem__(self, i):
        x = self.x[i] + self.noise * np.random.randn(*self.x[i].shape).astype(np.float32)
        return {"x": torch.from_numpy(x), "y": torch.tensor(self.y[i]), "token": f"toy-{i}"}

    @staticmethod
    def collate_fn(samples):
        return {"x": torch.stack([s["x"] for s in samples]), "y": torch.stack([s["y"] for s in samples]),
                "metas": [{"sample_token": s["token"]} for s in samples]}


@MODELS.register_module(force=True)
class ToyRegressor(BaseDetector):
    def __init__(self, dim=4, dropout=0.2):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(dim, 16), nn.ReLU(), nn.Dropout(dropout), nn.Linear(16, 1))
        self.epoch, self.epochs_seen = 0, []

    def set_epoch(self, epoch):
        """Epoch-dependent training targets, as NoisyGTProposals' per-epoch noise: the resume
        tests then also check that the runner passes the right epoch on after a resume."""
        self.epoch = epoch
        self.epochs_seen.append(epoch)

    def loss(self, batch, feats=None):
        pred = self.net(batch["x"]).squeeze(-1)
        return {"loss_mse": ((pred - batch["y"] - 0.1 * self.epoch) ** 2).mean()}

    def predict(self, batch, feats=None):
        return [{"value": v} for v in self.net(batch["x"]).squeeze(-1)]


@HOOKS.register_module(force=True)
class InterruptAtIter(Hook):
    """Raises KeyboardInterrupt after iteration ``at`` (simulates a kill mid-epoch)."""

    def __init__(self, at):
        self.at = at

    def after_train_iter(self, runner, batch_idx, data_batch=None, outputs=None):
        if runner.iter == self.at:
            raise KeyboardInterrupt


@HOOKS.register_module(force=True)
class SignalAtIter(Hook):
    """Sends this process ``signum`` (default SIGTERM) after iteration ``at`` (a scheduler's stop)."""

    def __init__(self, at, signum=15):
        self.at, self.signum = at, signum

    def after_train_iter(self, runner, batch_idx, data_batch=None, outputs=None):
        if runner.iter == self.at:
            import os
            os.kill(os.getpid(), self.signum)
