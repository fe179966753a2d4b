# The paper's DORT on BEVDepth for nuScenes (ResNet-50, 256x704, 1 past keyframe): the two-keyframe
# BEVDepth of ../bevdepth/bevdepth_r50_2key_nuscenes.py wrapped whole, its frustum (112 depth bins
# 2-58 m, 80 context channels) reused by DORT; the paper's refinement stage (./_base_/refinement.py:
# 0.8 m local volumes, RefineNet 256 -> 64), 3 iterations.
# Train the proposal detector first (dort train configs/bevdepth/bevdepth_r50_2key_nuscenes.py),
# then DORT with it frozen: --cfg-options
# model.proposal_checkpoint=work_dirs/bevdepth_r50_2key_nuscenes/latest.pth
_base_ = ['../bevdepth/bevdepth_r50_2key_nuscenes.py', './_base_/refinement.py']

model = dict(
    _delete_=True,
    type='DORT',
    proposal_detector={{_base_.model}},
    roi_extractor={{_base_.roi_extractor}},
    refine_head={{_base_.refine_head}},
    num_iters=3,
    freeze_proposal_detector=True,
    proposal_source='both',
    noisy_gt={{_base_.noisy_gt}},
    max_proposals=100,
    assigner=dict(type='NearestCenterAssigner', max_distance=2.0),
    proposal_checkpoint=None)
