"""A tiny BEVDepth config and a hand-built batch shared by the BEVDepth tests."""
import torch

C = 8  # context channels


def tiny_cfg(num_frames=1):
    """A BEVDepth with 8 context channels on a 32x32 BEV grid (+-8 m at 0.5 m), stride 16."""
    return dict(
        type="BEVDepth", num_frames=num_frames,
        img_backbone=dict(type="ResNet", depth=18, base_channels=8, out_indices=(1, 2, 3)),
        img_neck=dict(type="SECONDFPN", in_channels=(16, 32, 64), out_channels=(8, 8, 8),
                      upsample_strides=(0.5, 1, 2)),
        view_transformer=dict(type="LSSViewTransformer", in_channels=24, mid_channels=16,
                              context_channels=C, dbound=(1.0, 21.0, 1.0), xbound=(-8.0, 8.0, 0.5),
                              ybound=(-8.0, 8.0, 0.5), zbound=(-3.0, 5.0, 8.0), stride=16,
                              num_depth_blocks=1),
        bev_backbone=dict(type="ResNet", depth=18, in_channels=C * num_frames, base_channels=16,
                          num_stages=3, strides=(1, 2, 2), out_indices=(0, 1, 2), with_stem=False),
        bev_neck=dict(type="SECONDFPN", in_channels=(C * num_frames, 16, 32, 64), out_channels=(8, 8, 8, 8),
                      upsample_strides=(1, 1, 2, 4)),
        bbox_head=dict(type="CenterPointHead", in_channels=32, num_classes=10, shared_channels=16,
                  head_channels=16, bbox_coder=dict(type="CenterPointBBoxCoder", pc_range=(-8.0, -8.0),
                                                    voxel_size=(0.5, 0.5), out_size_factor=1,
                                                    score_threshold=0.0, max_num=50),
                  nms_radius=[1.0] * 10))


def tiny_batch(t=1, seed=0):
    """One sample, two cameras (front: looking +x, back: looking -x), 32x64 images."""
    g = torch.Generator().manual_seed(seed)
    n, h, w = 2, 32, 64
    k = torch.tensor([[32.0, 0.0, 32.0], [0.0, 32.0, 16.0], [0.0, 0.0, 1.0]])
    front = torch.tensor([[0.0, 0.0, 1.0, 1.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.5], [0, 0, 0, 1.0]])
    back = torch.diag(torch.tensor([-1.0, -1.0, 1.0, 1.0])) @ front
    depth_gt = torch.zeros(1, t, n, h, w)
    depth_gt[..., ::4, ::4] = torch.rand(1, t, n, h // 4, w // 4, generator=g) * 18 + 2
    ref2cur = torch.eye(4).repeat(1, t, 1, 1)
    ref2cur[:, 1:, 0, 3] = -1.0  # past frames 1 m behind
    return dict(
        img=torch.randn(1, t, n, 3, h, w, generator=g),
        intrinsics=k.expand(1, t, n, 3, 3).clone(), ida=torch.eye(3).expand(1, t, n, 3, 3).clone(),
        cam2ref=torch.stack([front, back]).expand(1, t, n, 4, 4).clone(), ref2cur=ref2cur,
        bda=torch.eye(4)[None], time_offsets=torch.arange(t, dtype=torch.float32)[None] * 0.5,
        frame_valid=torch.ones(1, t, dtype=torch.bool), depth_gt=depth_gt,
        gt_boxes=[torch.tensor([[5.0, 0.5, 0.8, 4.0, 1.8, 1.5, 0.1, 2.0, 0.0],
                                [-4.0, -1.0, 0.9, 0.8, 0.8, 1.7, 1.0, 0.0, 0.5]])],
        gt_labels=[torch.tensor([0, 8])], metas=[dict(sample_token="tiny")])
