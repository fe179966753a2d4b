# nuScenes v1.0 (real data), BEVDepth's data setting: 6 cameras at 256x704 (from 900x1600),
# BEVDepth's image augmentation (ida_aug_conf) and BEV augmentation (bda_aug_conf), lidar depth
# targets, class-balanced sampling (CBGS) for training.
# Data: `<data_root>/v1.0-trainval/*.json`, `<data_root>/samples/...`; cache the infos once with
# `dort create-infos --root data/nuscenes --version v1.0-trainval` (read from the tables otherwise).
# A config with past frames sets num_frames here AND in the dataset dicts (a base file's dicts
# are built with its own num_frames).
dataset_type = 'NuScenesDataset'
data_root = 'data/nuscenes'
version = 'v1.0-trainval'
info_file = 'dort_infos_v1.0-trainval.json'  # relative to data_root
class_names = ['car', 'truck', 'construction_vehicle', 'bus', 'trailer', 'barrier', 'motorcycle',
               'bicycle', 'pedestrian', 'traffic_cone']
num_frames = 1
final_dim = (256, 704)  # (H, W) the network sees

train_pipeline = [
    dict(type='LoadMultiViewImages'),
    dict(type='LoadAnnotations3D', classes=class_names),
    dict(type='ImageAug3D', final_dim=final_dim, resize_lim=(0.386, 0.55), bot_pct_lim=(0.0, 0.0),
         rot_lim=(-5.4, 5.4), rand_flip=True, is_train=True),
    dict(type='BEVAug3D', rot_lim=(-22.5, 22.5), scale_lim=(0.95, 1.05), flip_dx_ratio=0.5,
         flip_dy_ratio=0.5, is_train=True),
    # Nearest lidar point per 16 x 16 patch: the depth net's stride (the targets the depth loss
    # min-pools to, s^2 fewer pixels through the loader; 1 keeps the per-pixel map). The current
    # frame's only: BEVDepth's past frames run without gradients (num_frames=None: every frame's).
    dict(type='PointsToDepthTargets', downsample=16, num_frames=1),
    dict(type='NormalizeMultiViewImages', in_model=True),
    dict(type='PackDetInputs'),
]
test_pipeline = [
    dict(type='LoadMultiViewImages'),
    dict(type='ImageAug3D', final_dim=final_dim, is_train=False),
    dict(type='NormalizeMultiViewImages', in_model=True),
    dict(type='PackDetInputs'),
]

train_dataloader = dict(
    batch_size=8, num_workers=4,
    sampler=dict(type='CBGSSampler'),
    dataset=dict(type=dataset_type, root=data_root, version=version, split='train',
                 num_frames=num_frames, pipeline=train_pipeline, info_file=info_file))
val_dataloader = dict(
    batch_size=1, num_workers=4,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(type=dataset_type, root=data_root, version=version, split='val',
                 num_frames=num_frames, pipeline=test_pipeline, info_file=info_file, test_mode=True))
test_dataloader = val_dataloader

# nuScenes detection metrics (detection_cvpr_2019) on the predictions of the val/test loop.
val_evaluator = dict(type='NuScenesMetric')
test_evaluator = val_evaluator
