# The paper's long-range setting: DORT on BEVDepth with 8 frames (Table 5's "# frames" counts the
# current one: the current keyframe and 7 past ones, 3.5 s at 2 Hz), otherwise as
# dort_bevdepth_r50_nuscenes_1f.py. DORT samples the frustum the detector computes, so the
# detector itself runs on all 8 frames: its BEV encoder takes 8 x 80 channels, and it is trained
# with this frame count (dort train configs/dort/... needs an 8-frame BEVDepth checkpoint).
_base_ = ['./dort_bevdepth_r50_nuscenes_1f.py']

num_frames = 8
context_channels = 80
model = dict(
    proposal_detector=dict(
        num_frames=num_frames,
        bev_backbone=dict(in_channels=context_channels * num_frames),
        bev_neck=dict(in_channels=(context_channels * num_frames, 160, 320, 640))))
# The dataset dicts of the base were built with its num_frames: set it there too.
train_dataloader = dict(dataset=dict(num_frames=num_frames))
val_dataloader = dict(dataset=dict(num_frames=num_frames))
test_dataloader = val_dataloader
