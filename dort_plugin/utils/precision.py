"""float32 islands in an autocast (mixed-precision) training step.

Under ``torch.autocast`` every matrix product runs in half precision, the camera and frame
transforms included: bfloat16 keeps 8 bits of mantissa, so a point 50 m away moves by about 0.2 m
and a pixel coordinate near 700 by about 2 px. :func:`float32` runs a function with autocast off
and its floating arguments in float32, as mmcv's ``force_fp32`` does; the geometry (projections,
transforms, frustum points), the pooling of lifted features into volumes (whose sums half precision
would round at every step) and the losses use it. Outside autocast it changes nothing and copies
nothing.
"""
from __future__ import annotations

import contextlib
import functools

import torch

DEVICE_TYPES = ("cpu", "cuda")


def autocast_enabled() -> bool:
    """Whether an autocast region is active on the CPU or on CUDA."""
    return any(torch.is_autocast_enabled(d) for d in DEVICE_TYPES)


@contextlib.contextmanager
def autocast_off():
    """A region without autocast (on every device type where it was on)."""
    with contextlib.ExitStack() as stack:
        for d in DEVICE_TYPES:
            if torch.is_autocast_enabled(d):
                stack.enter_context(torch.autocast(d, enabled=False))
        yield


def to_float32(data):
    """``data`` with its floating tensors (also in dicts, lists, tuples) as float32."""
    if isinstance(data, torch.Tensor):
        return data.float() if data.is_floating_point() else data
    if isinstance(data, dict):
        return {k: to_float32(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return type(data)(to_float32(v) for v in data)
    return data


def float32(fn):
    """Decorator: ``fn`` runs in float32 with autocast off, its floating tensor arguments cast to
    float32 (see the module docstring)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if not autocast_enabled():
            return fn(*args, **kwargs)
        with autocast_off():
            return fn(*to_float32(args), **to_float32(kwargs))

    return wrapper
