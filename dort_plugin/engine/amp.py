"""Automatic mixed precision for training: which autocast dtype ``optim_wrapper`` asks for.

``optim_wrapper=dict(amp=True)`` trains under ``torch.autocast`` on the model's device, in the
device's half type unless ``amp_dtype`` names one (as mmengine's ``AmpOptimWrapper(dtype=...)``):

* CUDA: ``float16`` with a ``GradScaler`` (the runner makes it), or ``bfloat16`` without one;
* CPU: ``bfloat16`` (no scaler: bfloat16 has float32's exponent range). Convolutions and matrix
  products then run in bfloat16, which CPUs with AVX512-BF16 or AMX do several times faster than
  float32 (docs/results.md, "bfloat16 autocast on the CPU"); float16 autocast is refused there.

Only the training step is autocast; inference and evaluation stay in float32. Off by default: it
changes the last bits of every result (and more: bfloat16 keeps 8 bits of mantissa), so a config
opts in.
"""
from __future__ import annotations

import warnings

import torch

from registry import ConfigError

AMP_DTYPES = {"float16": torch.float16, "bfloat16": torch.bfloat16}
DEFAULT_DTYPE = {"cuda": "float16", "cpu": "bfloat16"}


def amp_dtype(optim_cfg: dict, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of ``optim_wrapper`` (``amp``, ``amp_dtype``) on ``device``, or None.

    Raises:
        ConfigError: ``amp`` is not a bool, ``amp_dtype`` is not a name of :data:`AMP_DTYPES`, or it
            asks for float16 on the CPU, or the device type has no autocast here.
    """
    amp, name = optim_cfg.get("amp", False), optim_cfg.get("amp_dtype")
    if not isinstance(amp, bool):
        raise ConfigError(f"optim_wrapper.amp must be True or False, got {amp!r}")
    if name is not None and name not in AMP_DTYPES:
        raise ConfigError(f"optim_wrapper.amp_dtype must be one of {sorted(AMP_DTYPES)} or None, got {name!r}")
    if not amp:
        return None
    if device.type not in DEFAULT_DTYPE:
        raise ConfigError(f"optim_wrapper.amp: no autocast for device {device.type!r} "
                         f"(CUDA and CPU have one)")
    name = name or DEFAULT_DTYPE[device.type]
    if device.type == "cpu" and name == "float16":
        raise ConfigError("optim_wrapper.amp_dtype='float16' on the CPU: use 'bfloat16' (or leave "
                         "amp_dtype unset), float16 autocast on the CPU is slow and needs loss scaling")
    if device.type == "cpu" and not _cpu_has_bf16():
        warnings.warn("optim_wrapper.amp: this CPU has no native bfloat16 (AVX512-BF16 or AMX), so "
                      "bfloat16 autocast is emulated and likely slower than float32", stacklevel=2)
    return AMP_DTYPES[name]


def _cpu_has_bf16() -> bool:
    check = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    return bool(check()) if check is not None else False
