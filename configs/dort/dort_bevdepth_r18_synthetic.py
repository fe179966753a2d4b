# DORT on the CPU-sized BEVDepth of ../bevdepth/bevdepth_r18_2key_synthetic.py (current + 1 past
# keyframe, 224x400 synthetic images): the proposal detector's model is wrapped whole, and DORT
# refines its boxes on local volumes sampled from its frustum (32 context channels).
# Local volumes of the paper's size and cells (./_base_/refinement.py; in the ego axes, see
# docs/paper_vs_ours.md). The refinement is sized for a CPU budget of minutes (chosen on the val
# split with benchmarks-style probes, docs/results.md "What made the refinement learn"):
# - RefineNet with two 32-channel blocks and a wider MLP: 3x faster than the paper's six blocks
#   at a quarter width, and as good when fitted alone to the detector's proposals;
# - the beta-NLL Laplacian (LaplacianLoss(beta=1)): with the plain Eq. 8 the net marks the detector's hard
#   proposals uncertain and then barely learns their residuals;
# - attribute weights: yaw left out (a weak detector's heading flips by pi are not residuals) and
#   velocity at 0.2 (CenterPoint's code weight): at full weight these large residuals drowned the
#   position signal, at 0.2 the velocity is still learned (which 'pred' motion needs);
# - proposals from the detector only: at this budget every step is spent on the error
#   distribution that is evaluated (set proposal_source='both' to add noisy ground truth);
# - one RefineNet for the BEV centre and one for the rest (z, size, heading, velocity): one shared
#   trunk learned the centre residual 3x worse when size or velocity joined the loss;
# - EMAHook: the average of the last ~50 iterates instead of the last one, whose noise undid the
#   refinement of the best-placed (highest-scored) proposals in some runs.
# The paper trains the proposal detector first and freezes it here: train
# ../bevdepth/bevdepth_r18_2key_synthetic.py, then pass its checkpoint, e.g. --cfg-options
# model.proposal_checkpoint=work_dirs/bevdepth_r18_2key_synthetic/latest.pth
_base_ = ['../bevdepth/bevdepth_r18_2key_synthetic.py', './_base_/refinement.py']

model = dict(
    _delete_=True,
    type='DORT',
    proposal_detector={{_base_.model}},
    roi_extractor={{_base_.roi_extractor}},
    refine_head={{_base_.synthetic_refine_head}},
    num_iters=3,
    freeze_proposal_detector=True,
    proposal_source='detector',
    noisy_gt={{_base_.noisy_gt}},
    max_proposals=50,
    assigner=dict(type='NearestCenterAssigner', max_distance=2.0),
    proposal_checkpoint=None)

custom_hooks = [dict(type='EMAHook', momentum=0.02)]
