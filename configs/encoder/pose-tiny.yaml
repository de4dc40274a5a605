# Relative-pose pretraining of the 6-channel early-fusion encoder of `tiny-p`: pairs of half A
# up to H = 16 keyframes apart, the second frame's pose in the first's robot frame regressed
# from the pooled tokens. ~390 pairs/s on 2 cores against ~46 samples/s of a tiny-p step.
encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4, in_chans: 6}
pretrain: {objective: relative_pose}
data: {splits: [train_a], gap_min: 1, gap_max: 16}
train:
  epochs: 10
  max_steps: 3000
  max_minutes: 8
  batch_size: 64
  lr: 1.0e-3
  warmup_fraction: 0.02
  workers: 1
  checkpoint_every: 500
