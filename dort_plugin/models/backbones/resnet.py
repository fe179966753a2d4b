"""ResNet-18/34/50/101 with torchvision's state-dict key names.

The module tree (``conv1``, ``bn1``, ``layer1.0.conv1``, ``layer1.0.downsample.0``, ...) mirrors
``torchvision.models.resnet`` (v1.5: the stride sits on the 3x3 conv of a bottleneck), so an
ImageNet checkpoint loads by name. Extra options serve CPU training and BEV encoding:
``base_channels`` shrinks every width, ``with_stem=False`` drops the 7x7 stem (a BEV encoder feeds
its input straight into ``layer1``), ``num_stages``/``strides`` choose the stages.
"""
from __future__ import annotations

import warnings

import torch
import torch.nn.functional as F
from torch import nn

from dort_plugin.registry import MODELS


class _ChannelsLastMaxPool(torch.autograd.Function):
    """Max pooling of an NCHW tensor computed by the channels-last kernel; its backward is the
    NCHW kernel's own (``max_pool2d_with_indices_backward``) on the same indices."""

    @staticmethod
    def forward(ctx, x, kernel_size, stride, padding):
        y, indices = F.max_pool2d(x.contiguous(memory_format=torch.channels_last), kernel_size, stride, padding,
                                  return_indices=True)
        # Indices count within each (H, W) plane, whatever the memory layout.
        indices = indices.contiguous()
        ctx.save_for_backward(x, indices)
        ctx.args = (kernel_size, stride, padding)
        return y.contiguous()

    @staticmethod
    def backward(ctx, grad):
        x, indices = ctx.saved_tensors
        kernel_size, stride, padding = ctx.args
        grad_x = torch.ops.aten.max_pool2d_with_indices_backward(
            grad.contiguous(), x, kernel_size, stride, padding, 1, False, indices)
        return grad_x, None, None, None


class ChannelsLastMaxPool2d(nn.MaxPool2d):
    """``nn.MaxPool2d`` whose forward on a CPU NCHW tensor runs torch's channels-last kernel.

    torch's CPU max pooling of an NCHW tensor is not vectorised over the channels: on the synthetic
    BEVDepth stem ((12, 16, 112, 200), 2 threads) its forward takes 13-24 ms, the channels-last
    kernel about 5 ms, conversions included. The backward stays the NCHW kernel's, on the same
    indices: both kernels pick the same element of a tie, so the output and the input's gradient
    are the same bit for bit (``tests/models/test_resnet.py``). Other devices, layouts and options
    (dilation, ceil mode) pool as ``nn.MaxPool2d``.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (x.device.type != "cpu" or x.dim() != 4 or not x.is_contiguous() or self.dilation != 1
                or self.ceil_mode or self.return_indices):
            return super().forward(x)
        if not (torch.is_grad_enabled() and x.requires_grad):
            return F.max_pool2d(x.contiguous(memory_format=torch.channels_last), self.kernel_size, self.stride,
                                self.padding).contiguous()
        return _ChannelsLastMaxPool.apply(x, self.kernel_size, self.stride, self.padding)


class BasicBlock(nn.Module):
    """Two 3x3 convs with identity shortcut (ResNet-18/34)."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    """1x1 -> 3x3 (strided) -> 1x1 bottleneck with 4x expansion (ResNet-50/101)."""

    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * self.expansion, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


ARCH_SETTINGS = {
    18: (BasicBlock, (2, 2, 2, 2)),
    34: (BasicBlock, (3, 4, 6, 3)),
    50: (Bottleneck, (3, 4, 6, 3)),
    101: (Bottleneck, (3, 4, 23, 3)),
}


@MODELS.register_module()
class ResNet(nn.Module):
    """ResNet trunk returning the feature maps of the stages in ``out_indices``.

    Args:
        depth: 18, 34, 50 or 101.
        in_channels: channels of the input (3 for images; the BEV channels for a BEV encoder).
        base_channels: width of the first stage (64 in torchvision; e.g. 16 for CPU training).
            Stage ``i`` has ``base_channels * 2**i * expansion`` output channels.
        num_stages: how many of the four stages to build.
        strides: stride of each stage (torchvision: ``(1, 2, 2, 2)``).
        out_indices: stages whose outputs are returned (0-based).
        with_stem: build ``conv1/bn1/relu/maxpool`` (stride 4); without it ``layer1`` sees the input.
        frozen_stages: -1 freezes nothing, 0 the stem, ``i`` the stem and ``layer1..layer{i}``.
        norm_eval: keep every BatchNorm in eval mode (frozen statistics) while training.
        init_cfg: ``dict(type='Pretrained', checkpoint=PATH)`` loads a torchvision-style file
            (optionally ``prefix='backbone.'`` to take the trunk out of a detector checkpoint).

    Shapes:
        input ``(B, in_channels, H, W)``; output: tuple of ``(B, C_i, H / s_i, W / s_i)``.
    """

    def __init__(self, depth: int = 50, in_channels: int = 3, base_channels: int = 64,
                 num_stages: int = 4, strides=(1, 2, 2, 2), out_indices=(0, 1, 2, 3),
                 with_stem: bool = True, frozen_stages: int = -1, norm_eval: bool = False,
                 init_cfg: dict | None = None):
        super().__init__()
        if depth not in ARCH_SETTINGS:
            raise ValueError(f"ResNet: depth={depth} is not one of {sorted(ARCH_SETTINGS)}")
        if not 1 <= num_stages <= 4 or len(strides) < num_stages:
            raise ValueError(f"ResNet: num_stages={num_stages} needs 1..4 stages and as many strides")
        if any(not 0 <= i < num_stages for i in out_indices):
            raise ValueError(f"ResNet: out_indices={tuple(out_indices)} outside 0..{num_stages - 1}")
        block, layers = ARCH_SETTINGS[depth]
        self.depth = depth
        self.out_indices = tuple(out_indices)
        self.with_stem = with_stem
        self.frozen_stages = frozen_stages
        self.norm_eval = norm_eval
        self.num_stages = num_stages
        self.inplanes = base_channels if with_stem else in_channels
        if with_stem:
            self.conv1 = nn.Conv2d(in_channels, base_channels, 7, 2, 3, bias=False)
            self.bn1 = nn.BatchNorm2d(base_channels)
            self.relu = nn.ReLU(inplace=True)
            self.maxpool = ChannelsLastMaxPool2d(3, 2, 1)
        self.out_channels = []
        for i in range(num_stages):
            planes = base_channels * 2 ** i
            setattr(self, f"layer{i + 1}", self._make_layer(block, planes, layers[i], strides[i]))
            self.out_channels.append(planes * block.expansion)
        self._init_weights()
        if init_cfg is not None:
            self.load_pretrained(init_cfg)
        self._freeze_stages()

    def _make_layer(self, block, planes: int, blocks: int, stride: int) -> nn.Sequential:
        downsample = None
        if stride != 1 or self.inplanes != planes * block.expansion:
            downsample = nn.Sequential(
                nn.Conv2d(self.inplanes, planes * block.expansion, 1, stride, bias=False),
                nn.BatchNorm2d(planes * block.expansion))
        layers = [block(self.inplanes, planes, stride, downsample)]
        self.inplanes = planes * block.expansion
        layers += [block(self.inplanes, planes) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def load_pretrained(self, init_cfg: dict) -> None:
        """Load a torchvision-style checkpoint (``fc.*`` ignored) from ``init_cfg['checkpoint']``.

        Raises:
            ValueError: on an unknown ``type``, a missing trunk key or a shape mismatch, naming
                the file and the key.
        """
        if init_cfg.get("type") != "Pretrained" or "checkpoint" not in init_cfg:
            raise ValueError(f"ResNet init_cfg={init_cfg!r}: expected dict(type='Pretrained', checkpoint=PATH)")
        path = init_cfg["checkpoint"]
        state = torch.load(path, map_location="cpu", weights_only=True)
        if isinstance(state, dict) and "state_dict" in state:
            state = state["state_dict"]
        prefix = init_cfg.get("prefix", "")
        state = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
        own = self.state_dict()
        missing = [k for k in own if k not in state]
        if missing:
            raise ValueError(f"ResNet checkpoint {path}: missing key {missing[0]!r} "
                             f"({len(missing)} missing in all)")
        for k, v in own.items():
            if state[k].shape != v.shape:
                raise ValueError(f"ResNet checkpoint {path}: key {k!r} has shape "
                                 f"{tuple(state[k].shape)}, expected {tuple(v.shape)}")
        unexpected = sorted(k for k in state if k not in own and not k.startswith("fc."))
        if unexpected:
            warnings.warn(f"ResNet checkpoint {path}: ignored {len(unexpected)} keys, e.g. {unexpected[0]!r}")
        self.load_state_dict({k: state[k] for k in own})

    def _frozen_modules(self) -> list:
        mods = []
        if self.frozen_stages >= 0 and self.with_stem:
            mods += [self.conv1, self.bn1]
        mods += [getattr(self, f"layer{i}") for i in range(1, min(self.frozen_stages, self.num_stages) + 1)]
        return mods

    def _freeze_stages(self) -> None:
        for m in self._frozen_modules():
            m.eval()
            for p in m.parameters():
                p.requires_grad = False

    def train(self, mode: bool = True):
        """Switch mode, keeping frozen stages (and all norms if ``norm_eval``) in eval mode."""
        super().train(mode)
        self._freeze_stages()
        if mode and self.norm_eval:
            for m in self.modules():
                if isinstance(m, nn.modules.batchnorm._BatchNorm):
                    m.eval()
        return self

    def forward(self, x: torch.Tensor) -> tuple:
        if self.with_stem:
            x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        outs = []
        for i in range(self.num_stages):
            x = getattr(self, f"layer{i + 1}")(x)
            if i in self.out_indices:
                outs.append(x)
        return tuple(outs)
