"""The network's image input: ``img`` normalised in the loader, or here, in the model's step.

``NormalizeMultiViewImages()`` normalises in the loader's worker and the batch carries float32
images. ``NormalizeMultiViewImages(in_model=True)`` leaves them uint8 and records the mean, std and
channel order in each sample's ``metas['img_norm']``; the detectors then normalise the whole batch
here, on its device (as mmdet3d's ``Det3DDataPreprocessor`` does). A quarter of the bytes crosses
from the worker (and to a GPU), and the worker does less of the work that competes with the step
for the cores. The operations are the table's (float32 ``(x - mean) / std`` of the integer
values), so the images are the same to the bit either way.
"""
from __future__ import annotations

import torch


def normalized_images(img: torch.Tensor, metas, owner: str) -> torch.Tensor:
    """``img`` as the network's float32 input.

    Args:
        img: ``(..., 3, H, W)`` float32 (normalised in the loader: returned as it is) or uint8 in
            the loader's channel order (normalised here).
        metas: the batch's per-sample metas; for uint8 images each needs ``img_norm = dict(mean,
            std, to_rgb)``, the same for every sample.
        owner: detector name for error messages.

    Returns:
        float32 tensor of ``img``'s shape, RGB when ``to_rgb``.
    """
    if img.dtype != torch.uint8:
        return img
    norms = [m.get("img_norm") for m in (metas or [])]
    if not norms or any(n is None for n in norms):
        token = next((m.get("sample_token") for m in metas or [] if m.get("img_norm") is None), None)
        raise ValueError(f"{owner}: the batch's images are uint8 but sample {token!r} records no img_norm; "
                         "add NormalizeMultiViewImages (in_model=True keeps them uint8) to the pipeline")
    norm = norms[0]
    if any(n != norm for n in norms[1:]):
        raise ValueError(f"{owner}: the samples of one batch record different img_norm: {norm} and "
                         f"{next(n for n in norms if n != norm)}")
    shape = (3, 1, 1)
    mean = torch.tensor(norm["mean"], dtype=torch.float32, device=img.device).view(shape)
    std = torch.tensor(norm["std"], dtype=torch.float32, device=img.device).view(shape)
    # The flip copies uint8 (a quarter of the float bytes); then one float buffer, updated in place.
    out = (img.flip(-3) if norm["to_rgb"] else img).to(torch.float32)
    return out.sub_(mean).div_(std)
