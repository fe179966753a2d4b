"""The PGD detector's training pipeline drops the lidar depth targets, which PGD does not read:
the same batches less ``depth_gt``, the same losses; DORT on PGD, whose depth net needs them, keeps
them (``test_dort_configs.py`` checks its depth loss)."""
from pathlib import Path

import numpy as np
import torch

import dort_plugin.datasets  # noqa: F401  (registers the dataset and transforms)
import dort_plugin.models  # noqa: F401  (registers the components)
from dort_plugin.datasets.collate import collate
from dort_plugin.registry import DATASETS, MODELS
from registry import Config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def batch_of(cfg, pipeline, root, index: int) -> dict:
    dataset = DATASETS.build(dict(cfg.train_dataloader.dataset.to_dict(), root=str(root), pipeline=pipeline))
    np.random.seed(0)  # the training augmentations draw from numpy's global generator
    return collate([dataset[index]])


def test_pgd_learns_the_same_without_the_depth_targets(synthetic_root):
    pgd = Config.fromfile(str(CONFIGS / "pgd" / "pgd_r18_synthetic.py"))
    with_depth = Config.fromfile(str(CONFIGS / "dort" / "dort_pgd_r18_synthetic.py")).train_dataloader.dataset.pipeline
    kinds = lambda p: [t["type"] for t in p]  # noqa: E731
    assert "PointsToDepthTargets" in kinds(with_depth)
    assert kinds(pgd.train_dataloader.dataset.pipeline) == [k for k in kinds(with_depth) if k != "PointsToDepthTargets"]
    lean = batch_of(pgd, pgd.train_dataloader.dataset.pipeline, synthetic_root, 3)
    full = batch_of(pgd, with_depth, synthetic_root, 3)
    assert set(full) - set(lean) == {"depth_gt"} and float(full["depth_gt"].max()) > 0
    for key, value in lean.items():
        if isinstance(value, torch.Tensor):
            assert torch.equal(value, full[key]), key
    torch.manual_seed(0)
    model = MODELS.build(pgd.model.to_dict()).train()
    losses = [{k: float(v.detach()) for k, v in model.loss(b).items()} for b in (lean, full)]
    assert losses[0] == losses[1] and all(np.isfinite(list(losses[0].values())))
