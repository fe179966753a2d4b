"""A checkpoint write that fails half-way leaves the previous checkpoint intact (issue 22)."""
import pytest
import torch
from test_resume import toy_cfg

from dort_plugin.engine.checkpoint import atomic_torch_save, load_checkpoint
from dort_plugin.engine.runner import Runner


class DiskFull(OSError):
    pass


def failing_save_after(num_ok, monkeypatch):
    """Makes ``torch.save`` fail from its ``num_ok + 1``-th call on, after writing a few bytes.

    Like a real interrupted ``torch.save`` it truncates and partly writes its target first (a path
    is opened for writing, a file object is written to).
    """
    real_save, calls = torch.save, []

    def save(obj, f, *args, **kwargs):
        calls.append(f)
        if len(calls) <= num_ok:
            return real_save(obj, f, *args, **kwargs)
        if hasattr(f, "write"):
            f.write(b"PK\x03\x04 truncated")
        else:
            with open(f, "wb") as fh:
                fh.write(b"PK\x03\x04 truncated")
        raise DiskFull("no space left on device")
    monkeypatch.setattr(torch, "save", save)


def test_a_failing_write_keeps_the_previous_file_loadable_and_unchanged(tmp_path, monkeypatch):
    path = tmp_path / "latest.pth"
    atomic_torch_save({"state_dict": {"w": torch.arange(3.0)}, "meta": {"epoch": 1}}, path)
    before = path.read_bytes()
    failing_save_after(0, monkeypatch)
    with pytest.raises(DiskFull):
        atomic_torch_save({"state_dict": {"w": torch.zeros(3)}, "meta": {"epoch": 2}}, path)
    assert path.read_bytes() == before
    assert torch.equal(load_checkpoint(path)["state_dict"]["w"], torch.arange(3.0))
    assert [p.name for p in tmp_path.iterdir()] == ["latest.pth"]   # no temporary file left over


def test_a_run_killed_while_saving_resumes_from_the_last_complete_checkpoint(tmp_path, monkeypatch):
    # Epoch 1 saves epoch_1.pth and latest.pth, epoch 2 saves epoch_2.pth; then its latest.pth
    # write fails half-way.
    failing_save_after(3, monkeypatch)
    with pytest.raises(DiskFull):
        Runner(toy_cfg(tmp_path), progress=False).train()
    monkeypatch.undo()
    saved = load_checkpoint(tmp_path / "latest.pth")
    assert saved["meta"]["epoch"] == 1
    assert load_checkpoint(tmp_path / "epoch_2.pth")["meta"]["epoch"] == 2
    epoch_1 = load_checkpoint(tmp_path / "epoch_1.pth")["state_dict"]
    assert saved["state_dict"].keys() == epoch_1.keys()
    assert all(torch.equal(saved["state_dict"][k], epoch_1[k]) for k in epoch_1)
    # Resuming from it finishes the run.
    Runner(toy_cfg(tmp_path), resume=True, progress=False).train()
    assert load_checkpoint(tmp_path / "latest.pth")["meta"]["epoch"] == 3
