# Relative-pose pretraining of the 6-channel early-fusion encoder of `tiny-p`: pairs of half A
# up to H = 16 keyframes apart, the second frame's pose in the first's robot frame regressed
# from the pooled tokens. Measured on the 2-core dev machine: 3.7 steps of 64 pairs/s with the
# loader in the training process (3.0 with one loader worker, which competes for the 2 cores),
# so 1 100 steps take ~5 min; a tiny-p world-model step of 16 samples takes ~0.4 s.
encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4, in_chans: 6}
pretrain: {objective: relative_pose}
data: {splits: [train_a], gap_min: 1, gap_max: 16, mirror: 0.5}  # mirror: half the pairs flipped left-right (y, θ negated)
train:
  epochs: 10
  max_steps: 1100
  max_minutes: 6
  batch_size: 64
  lr: 1.0e-3
  warmup_fraction: 0.02
  workers: 0
  checkpoint_every: 500
