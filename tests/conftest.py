"""Shared fixtures of the test suite."""
import pytest
import torch

from dort_plugin.datasets.synthetic import generate_synthetic_dataset
from dort_plugin.engine.runner import move_to_device

# Model tests run on every device present: the CPU always, CUDA too when there is a GPU.
DEVICES = ("cpu", "cuda") if torch.cuda.is_available() else ("cpu",)

# The tiny synthetic dataset every data test reads: 3 train scenes + 1 val scene, 6 keyframes each.
SYNTHETIC_VERSION = "v1.0-trainval"
SYNTHETIC_SCENES = 4
SYNTHETIC_SAMPLES_PER_SCENE = 6
SYNTHETIC_IMAGE_SIZE = (192, 112)  # (width, height), both divisible by 16
SYNTHETIC_SEED = 0


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory):
    """Root (pathlib.Path) of a tiny synthetic nuScenes-layout dataset (version ``v1.0-trainval``),
    generated once per test session. Treat it as read-only: copy it before changing files."""
    root = tmp_path_factory.mktemp("synthetic_nuscenes")
    return generate_synthetic_dataset(root, num_scenes=SYNTHETIC_SCENES,
                                      samples_per_scene=SYNTHETIC_SAMPLES_PER_SCENE, seed=SYNTHETIC_SEED,
                                      image_size=SYNTHETIC_IMAGE_SIZE, version=SYNTHETIC_VERSION,
                                      progress=False)


@pytest.fixture(params=DEVICES)
def device(request):
    """The device a model test runs on (parametrised: ``cpu``, and ``cuda`` when available).

    On CUDA, TF32 is off for the test (cuDNN convolutions default to it): float32 keeps its full
    precision, as on the CPU, so the tolerances the CPU run asserts hold on the GPU too."""
    dev = torch.device(request.param)
    if dev.type != "cuda":
        yield dev
        return
    saved = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = False
    try:
        yield dev
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = saved


@pytest.fixture
def to_device(device):
    """Moves a batch (tensors in dicts, lists, tuples) to the test's ``device``."""
    return lambda data: move_to_device(data, device)
