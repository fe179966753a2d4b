# DORT on the CPU-sized PGD-style detector of ../pgd/pgd_r18_synthetic.py, with 1 past keyframe.
# PGD has no frustum: DORT lifts PGD's image features (one 1/16 map, 96 channels) with its own
# LSSViewTransformer (depth net only, trained by its depth loss on the lidar targets; the BEV
# grid arguments are unused), bins 2-42 m at 1 m and 32 context channels as the synthetic BEVDepth.
# Local volumes of the paper's size (ego axes, docs/paper_vs_ours.md); the refinement of
# dort_bevdepth_r18_synthetic.py, tuned there for a CPU budget of minutes (two 32-channel blocks,
# the beta-NLL Laplacian with yaw left out and velocity at 0.2, one net for the BEV centre and one
# for the rest, the detector's proposals only, EMA weights). With the earlier untuned head (six
# blocks 64..16, the plain Laplacian, noisy ground truth as extra proposals) DORT learned the
# noisy-GT residuals and did not improve PGD at all (docs/results.md, the paper's tables).
# PGD detects on the current frame only; the past frame
# feeds DORT's cost volumes. Train ../pgd/pgd_r18_synthetic.py first and pass its checkpoint:
# --cfg-options model.proposal_checkpoint=work_dirs/pgd_r18_synthetic/latest.pth
_base_ = ['../pgd/pgd_r18_synthetic.py', './_base_/refinement.py']

num_frames = 2
model = dict(
    _delete_=True,
    type='DORT',
    proposal_detector={{_base_.model}},
    view_transformer=dict(type='LSSViewTransformer', in_channels=96, mid_channels=64,
                          context_channels=32, dbound=(2.0, 42.0, 1.0), stride=16,
                          num_depth_blocks=1, with_aspp=False),
    roi_extractor={{_base_.roi_extractor}},
    refine_head={{_base_.synthetic_refine_head}},
    num_iters=3,
    freeze_proposal_detector=True,
    proposal_source='detector',
    noisy_gt={{_base_.noisy_gt}},
    max_proposals=50,
    assigner=dict(type='NearestCenterAssigner', max_distance=2.0),
    depth_loss_weight=3.0,
    proposal_checkpoint=None)
# The dataset dicts of the base were built with its num_frames: set it there too.
custom_hooks = [dict(type='EMAHook', momentum=0.02)]
# DORT's depth net learns from the lidar depth targets that the PGD detector's pipeline drops.
train_dataloader = dict(dataset=dict(num_frames=num_frames, pipeline={{_base_.train_pipeline}}))
val_dataloader = dict(dataset=dict(num_frames=num_frames))
test_dataloader = val_dataloader
