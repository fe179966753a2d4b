# The paper's DORT on the PGD-style detector for nuScenes (ResNet-50, 256x704, 1 past keyframe).
# PGD has no frustum: DORT lifts PGD's image features (one 1/16 map, 256 channels) with its own
# LSSViewTransformer, BEVDepth's depth net of ../_base_/models/bevdepth_r50.py (112 bins 2-58 m,
# 80 context channels, ASPP; the BEV grid arguments are unused), trained by its depth loss on the
# lidar targets. Local volumes and RefineNet as dort_bevdepth_r50_nuscenes_1f.py.
# Train the detector first (dort train configs/pgd/pgd_r50_nuscenes.py), then DORT with it frozen:
# --cfg-options model.proposal_checkpoint=work_dirs/pgd_r50_nuscenes/latest.pth
_base_ = ['../pgd/pgd_r50_nuscenes.py', './_base_/refinement.py']

num_frames = 2
model = dict(
    _delete_=True,
    type='DORT',
    proposal_detector={{_base_.model}},
    view_transformer=dict(type='LSSViewTransformer', in_channels=256, mid_channels=512,
                          context_channels=80, dbound=(2.0, 58.0, 0.5), stride=16,
                          num_depth_blocks=3, with_aspp=True),
    roi_extractor={{_base_.roi_extractor}},
    refine_head={{_base_.refine_head}},
    num_iters=3,
    freeze_proposal_detector=True,
    proposal_source='both',
    noisy_gt={{_base_.noisy_gt}},
    max_proposals=100,
    assigner=dict(type='NearestCenterAssigner', max_distance=2.0),
    depth_loss_weight=3.0,
    proposal_checkpoint=None)
# The dataset dicts of the base were built with its num_frames: set it there too.
# DORT's depth net learns from the lidar depth targets that the PGD detector's pipeline drops.
train_dataloader = dict(dataset=dict(num_frames=num_frames, pipeline={{_base_.train_pipeline}}))
val_dataloader = dict(dataset=dict(num_frames=num_frames))
test_dataloader = val_dataloader
