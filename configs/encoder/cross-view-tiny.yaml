# Cross-view completion (CroCo-style) of the 6-channel early-fusion encoder of `tiny-p`: the
# observation is masked, a second frame of the same video up to H = 16 keyframes ahead is
# shown whole. Frames of both training halves, no poses.
encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4, in_chans: 6}
pretrain: {objective: cross_view, mask_ratio: 0.75, decoder_width: 128, decoder_depth: 1}
data: {gap_min: 1, gap_max: 16}
train:
  epochs: 4
  max_steps: 3000
  max_minutes: 6
  batch_size: 64
  lr: 1.0e-3
  warmup_fraction: 0.05
  workers: 1
  checkpoint_every: 500
