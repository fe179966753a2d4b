"""ConcatDataset: several datasets read as one, in order, with unique sample tokens; the runner's
training loader reads it (the sampler covers every sample of both)."""
import pytest

import dort_plugin.datasets  # noqa: F401  (registers the datasets)
from dort_plugin.registry import DATASETS

VERSION = "v1.0-trainval"


def part(root, split):
    # The identity pipeline: each item is the dataset's own results dict.
    return dict(type="NuScenesDataset", root=str(root), version=VERSION, split=split, num_frames=2)


def test_indices_run_through_the_datasets_in_order(synthetic_root):
    train, val = DATASETS.build(part(synthetic_root, "train")), DATASETS.build(part(synthetic_root, "val"))
    both = DATASETS.build(dict(type="ConcatDataset", datasets=[part(synthetic_root, "train"),
                                                               part(synthetic_root, "val")]))
    assert (len(train), len(val)) == (18, 6)  # 3 train scenes and 1 val scene of 6 keyframes
    assert len(both) == 24
    assert [i["token"] for i in both.infos] == [i["token"] for i in train.infos + val.infos]
    assert both.locate(17) == (0, 17) and both.locate(18) == (1, 0) and both.locate(-1) == (1, 5)
    for idx, (ds, inner) in ((0, (train, 0)), (17, (train, 17)), (18, (val, 0)), (23, (val, 5))):
        assert both[idx]["frames"][0]["token"] == ds[inner]["frames"][0]["token"]
        assert both[idx]["sample_idx"] == inner  # each dataset numbers its own samples
    assert both.collate_fn is train.collate_fn
    with pytest.raises(IndexError, match="24 samples"):
        both[24]


def test_duplicate_tokens_and_no_dataset_are_refused(synthetic_root):
    with pytest.raises(ValueError, match=r"sample token \w+ is in datasets 0 .*split=train.* and 1"):
        DATASETS.build(dict(type="ConcatDataset", datasets=[part(synthetic_root, "train"),
                                                            part(synthetic_root, "train")]))
    with pytest.raises(ValueError, match="datasets is empty"):
        DATASETS.build(dict(type="ConcatDataset", datasets=[]))


def test_the_training_loader_covers_both_datasets(synthetic_root, tmp_path):
    from dort_plugin.engine.runner import Runner
    from registry import Config

    cfg = Config(dict(model=dict(type="NoisyGTProposals"), work_dir=str(tmp_path), seed=0,
                      train_dataloader=dict(batch_size=4, dataset=dict(type="ConcatDataset", datasets=[
                          part(synthetic_root, "train"), part(synthetic_root, "val")]))))
    runner = Runner(cfg, work_dir=str(tmp_path), progress=False)
    loader = runner.build_dataloader(cfg.train_dataloader, train=True)
    # Without PackDetInputs, collate keeps each sample's frames as a list.
    tokens = [frames[0]["token"] for batch in loader for frames in batch["frames"]]
    assert len(tokens) == 24
    assert sorted(tokens) == sorted(i["token"] for i in DATASETS.build(cfg.train_dataloader.dataset).infos)
