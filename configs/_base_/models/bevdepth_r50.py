# BEVDepth's model (bev_depth_lss_r50_256x704_128x128_24e) for 256x704 nuScenes images:
# ResNet-50 (ImageNet, torchvision weights), features at 1/16 (16x44), depth bins 2-58 m at 0.5 m
# (112 bins, BEVDepth's choice; DORT's text says 0-60 m, the first 2 m hold no visible ground and
# are dropped as in BEVDepth), BEV grid +-51.2 m at 0.8 m (128x128), 80 context channels.
# Runnable configs (configs/bevdepth/) add the data, schedule and runtime pieces and may scale
# the model down. One frame here; the temporal configs set num_frames (the dataset bases own that
# variable name, so it is not defined here: bases may not share keys).

context_channels = 80
dbound = (2.0, 58.0, 0.5)
xbound = (-51.2, 51.2, 0.8)
ybound = (-51.2, 51.2, 0.8)
zbound = (-5.0, 3.0, 8.0)
# Circle-NMS radius (m) per class, in CLASSES order: BEVDepth's per-task thresholds are squared
# distances (4, 12, 10, 1, 0.85, 0.175); these are their square roots.
nms_radius = [2.0, 3.46, 3.46, 3.16, 3.16, 1.0, 0.92, 0.92, 0.42, 0.42]

model = dict(
    type='BEVDepth',
    num_frames=1,
    img_backbone=dict(type='ResNet', depth=50, frozen_stages=0, norm_eval=False,
                      out_indices=(0, 1, 2, 3),
                      # torchvision's ImageNet file (resnet50-0676ba61.pth); put it here.
                      init_cfg=dict(type='Pretrained', checkpoint='checkpoints/resnet50-0676ba61.pth')),
    img_neck=dict(type='SECONDFPN', in_channels=(256, 512, 1024, 2048),
                  out_channels=(128, 128, 128, 128), upsample_strides=(0.25, 0.5, 1, 2)),
    view_transformer=dict(type='LSSViewTransformer', in_channels=512, mid_channels=512,
                          context_channels=context_channels, dbound=dbound, xbound=xbound,
                          ybound=ybound, zbound=zbound, stride=16, num_depth_blocks=3,
                          with_aspp=True),
    bev_backbone=dict(type='ResNet', depth=18, in_channels=context_channels,
                      base_channels=160, num_stages=3, strides=(1, 2, 2), out_indices=(0, 1, 2),
                      with_stem=False),
    bev_neck=dict(type='SECONDFPN', in_channels=(context_channels, 160, 320, 640),
                  out_channels=(64, 64, 64, 128), upsample_strides=(1, 2, 4, 8)),
    bbox_head=dict(type='CenterPointHead', in_channels=320, num_classes=10, shared_channels=64,
                   head_channels=64,
                   bbox_coder=dict(type='CenterPointBBoxCoder', pc_range=(xbound[0], ybound[0]),
                                   voxel_size=(xbound[2], ybound[2]), out_size_factor=1,
                                   post_center_range=(-61.2, -61.2, -10.0, 61.2, 61.2, 10.0),
                                   max_num=500, score_threshold=0.1),
                   gaussian_overlap=0.1, min_radius=2,
                   code_weights=(1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5),
                   loss_heatmap=dict(type='GaussianFocalLoss', loss_weight=1.0),
                   loss_bbox=dict(type='L1Loss', loss_weight=0.25),
                   nms_radius=nms_radius, post_max_size=500),
    detach_past=True,
    depth_loss_weight=3.0)
