# DORT's refinement stage in the paper's setting (Sec. 4.2-4.3, Appendix A), shared by the
# configs/dort/ wrappers, which name these pieces in their `model` as {{_base_.<name>}}.

# Local volumes: 0.8 m cells over [-5, 5] m x [-5, 5] m horizontally and [-2, 4] m in z (the
# paper's [-4, 2] m in camera terms, y down), axis-aligned; the past frames are sampled where the
# predicted velocity puts the object ('static': ego motion only, 'gt': an ablation).
roi_extractor = dict(type='LocalVolumeRoIExtractor', xy_range=(-5.0, 5.0), z_range=(-2.0, 4.0),
                     cell_size=0.8, axes='ego', cells='fit', motion='pred')
# RefineNet blocks 256, 256, 256, 64, 64, 64 and a 4-layer MLP. Fusion of the per-frame estimates:
# the lower the predicted sigma, the larger the weight (softmax over -sigma); the literal Eq. 9
# (weights e^sigma) favours the less certain estimate and is kept as fusion='paper'.
refine_head = dict(type='RecurrentRefineHead', block_channels=(256, 256, 256, 64, 64, 64),
                   mlp_channels=(256, 128, 64), fusion='softmax_neg_sigma')
# The CPU-sized refinement of the synthetic DORT configs, tuned there for a budget of minutes
# (../dort_bevdepth_r18_synthetic.py says why each setting): two 32-channel blocks, the beta-NLL
# Laplacian with yaw left out and velocity at 0.2, one net for the BEV centre and one for the rest.
synthetic_refine_head = dict(type='RecurrentRefineHead', block_channels=(32, 32),
                             mlp_channels=(128, 64, 32), fusion='softmax_neg_sigma',
                             loss_refine=dict(type='LaplacianLoss', beta=1.0,
                                              attribute_weights=(1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.2, 0.2)),
                             attribute_groups=((0, 1), (2, 3, 4, 5, 6, 7, 8)))
# Training-proposal augmentation: ground truth with the errors of a monocular detector (0.5 m +
# 5 % of the distance along the camera ray, 0.2 m in BEV, 0.5 m/s), 10 % dropped, 10 % false boxes.
noisy_gt = dict(type='NoisyGTProposals', center_std=0.2, depth_std=0.5, depth_rel_std=0.05,
                size_std=0.05, yaw_std=0.1, velocity_std=0.5, drop_rate=0.1, false_rate=0.1,
                false_range=(-51.2, -51.2, 51.2, 51.2), seed=0)
