# DORT on the CPU-sized PGD-style detector of ../pgd/pgd_r18_synthetic.py, with 1 past keyframe.
# PGD has no frustum: DORT lifts PGD's image features (one 1/16 map, 96 channels) with its own
# LSSViewTransformer (depth net only, trained by its depth loss on the lidar targets; the BEV
# grid arguments are unused), bins 2-42 m at 1 m and 32 context channels as the synthetic BEVDepth.
# Local volumes of the paper's size (ego axes, docs/paper_vs_ours.md); RefineNet at a quarter of
# the paper's width with the plain Laplacian loss (the CPU-budget tuning of
# dort_bevdepth_r18_synthetic.py was not repeated for PGD, whose own depth net DORT trains jointly
# here). PGD detects on the current frame only; the past frame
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
    refine_head=dict(type='RecurrentRefineHead', block_channels=(64, 64, 64, 16, 16, 16),
                     mlp_channels=(64, 32, 16), fusion='softmax_neg_sigma'),
    num_iters=3,
    freeze_proposal_detector=True,
    proposal_source='both',
    noisy_gt={{_base_.noisy_gt}},
    max_proposals=50,
    assigner=dict(type='NearestCenterAssigner', max_distance=2.0),
    depth_loss_weight=3.0,
    proposal_checkpoint=None)
# The dataset dicts of the base were built with its num_frames: set it there too.
train_dataloader = dict(dataset=dict(num_frames=num_frames))
val_dataloader = dict(dataset=dict(num_frames=num_frames))
test_dataloader = val_dataloader
