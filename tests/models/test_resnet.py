"""ResNet: torchvision key names and shapes, pretrained loading, frozen stages, norm eval."""
import pytest
import torch

from dort_plugin.models.backbones import ResNet
from dort_plugin.registry import MODELS

# Expected (key, shape) pairs of torchvision's resnet18 / resnet50 state dicts.
R18_KEYS = {
    "conv1.weight": (64, 3, 7, 7),
    "bn1.running_mean": (64,),
    "layer1.0.conv1.weight": (64, 64, 3, 3),
    "layer2.0.downsample.0.weight": (128, 64, 1, 1),
    "layer2.0.downsample.1.num_batches_tracked": (),
    "layer4.1.bn2.running_var": (512,),
}
R50_KEYS = {
    "layer1.0.conv3.weight": (256, 64, 1, 1),
    "layer1.0.downsample.0.weight": (256, 64, 1, 1),
    "layer3.5.conv2.weight": (256, 256, 3, 3),
    "layer4.2.bn3.weight": (2048,),
}
# torchvision's parameter counts (11,689,512 and 25,557,032) minus the fc layer.
PARAMS = {18: 11_689_512 - (512 * 1000 + 1000), 50: 25_557_032 - (2048 * 1000 + 1000)}


@pytest.mark.parametrize("depth,expected", [(18, R18_KEYS), (50, R50_KEYS)])
def test_torchvision_keys_and_parameter_count(depth, expected, device):
    net = ResNet(depth=depth).to(device)
    state = net.state_dict()
    for key, shape in expected.items():
        assert tuple(state[key].shape) == shape, key
    assert sum(p.numel() for p in net.parameters()) == PARAMS[depth]
    assert not any(k.startswith("fc.") for k in state)


def test_output_strides_and_small_variant(device):
    net = MODELS.build(dict(type="ResNet", depth=18, base_channels=16, out_indices=(1, 2, 3))).to(device)
    outs = net(torch.zeros(1, 3, 64, 96, device=device))
    assert [tuple(o.shape) for o in outs] == [(1, 32, 8, 12), (1, 64, 4, 6), (1, 128, 2, 3)]
    assert net.out_channels == [16, 32, 64, 128]


def test_without_stem_for_bev(device):
    net = ResNet(depth=18, in_channels=40, base_channels=32, num_stages=3, strides=(1, 2, 2),
                 out_indices=(0, 1, 2), with_stem=False).to(device)
    outs = net(torch.zeros(2, 40, 32, 32, device=device))
    assert [tuple(o.shape) for o in outs] == [(2, 32, 32, 32), (2, 64, 16, 16), (2, 128, 8, 8)]


def test_pretrained_loading(tmp_path, device):
    src = ResNet(depth=18, base_channels=8)
    state = dict(src.state_dict())
    state["fc.weight"] = torch.zeros(1000, 64)  # torchvision files carry the classifier
    path = tmp_path / "r18.pth"
    torch.save(state, path)
    net = ResNet(depth=18, base_channels=8, init_cfg=dict(type="Pretrained", checkpoint=str(path))).to(device)
    for k, v in src.state_dict().items():
        assert torch.equal(net.state_dict()[k], v.to(device)), k


def test_pretrained_errors_name_file_and_key(tmp_path):
    state = ResNet(depth=18, base_channels=8).state_dict()
    bad = dict(state)
    del bad["layer3.1.conv2.weight"]
    torch.save(bad, tmp_path / "missing.pth")
    with pytest.raises(ValueError, match=r"missing\.pth.*layer3\.1\.conv2\.weight"):
        ResNet(depth=18, base_channels=8, init_cfg=dict(type="Pretrained", checkpoint=str(tmp_path / "missing.pth")))
    torch.save(state, tmp_path / "narrow.pth")
    with pytest.raises(ValueError, match=r"narrow\.pth.*conv1\.weight"):
        ResNet(depth=18, base_channels=16, init_cfg=dict(type="Pretrained", checkpoint=str(tmp_path / "narrow.pth")))


def test_frozen_stages_and_norm_eval(device):
    net = ResNet(depth=18, base_channels=8, frozen_stages=1, norm_eval=True).to(device).train()
    assert not net.conv1.weight.requires_grad
    assert not any(p.requires_grad for p in net.layer1.parameters())
    assert all(p.requires_grad for p in net.layer2.parameters())
    assert not any(m.training for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d))
    before = net.layer2[0].bn1.running_mean.clone()
    net(torch.randn(2, 3, 32, 32).to(device))
    assert torch.equal(before, net.layer2[0].bn1.running_mean)
    net2 = ResNet(depth=18, base_channels=8, frozen_stages=0).to(device).train()
    assert not net2.bn1.training and net2.layer1[0].bn1.training


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_stem_pool_equals_nchw_max_pooling_values_and_gradients(dtype, device):
    """The stem's pool (channels-last on the CPU) against nn.MaxPool2d on the NCHW tensor, on an
    input full of ties (a few integer levels, half of it zero as after a ReLU): the same output,
    layout and input gradient, bit for bit."""
    from dort_plugin.models.backbones.resnet import ChannelsLastMaxPool2d
    g = torch.Generator().manual_seed(0)
    base = torch.randint(-2, 3, (3, 5, 17, 24), generator=g).clamp(min=0).to(dtype).to(device)
    grad = torch.randn(3, 5, 9, 12, generator=g).to(dtype).to(device)
    outs = []
    for pool in (ChannelsLastMaxPool2d(3, 2, 1), torch.nn.MaxPool2d(3, 2, 1)):
        x = base.clone().requires_grad_(True)
        y = pool(x)
        y.backward(grad)
        outs.append((y.detach(), x.grad, y.is_contiguous()))
    (y, gx, contiguous), (y_ref, gx_ref, _) = outs
    assert contiguous and torch.equal(y, y_ref) and torch.equal(gx, gx_ref)
    assert (gx_ref != 0).sum() < base.numel() // 2   # the ties decide where most gradients go
    with torch.no_grad():                            # the past frames' and inference's path
        assert torch.equal(ChannelsLastMaxPool2d(3, 2, 1)(base), y_ref)
    dilated = ChannelsLastMaxPool2d(3, 1, 1, dilation=2)(base)  # an option it passes on to torch
    assert torch.equal(dilated, torch.nn.MaxPool2d(3, 1, 1, dilation=2)(base))
    model = ResNet(depth=18, base_channels=8).to(device)
    assert isinstance(model.maxpool, ChannelsLastMaxPool2d)
