data:
  dataset: runs/ship/demo/data
  splits:
  - train_a
  gap_min: 1
  gap_max: 16
  stride: 1
  crop_aspect: 0.0
  mirror: 0.5
  cross_trajectory: 0.0
  cross_radius_m: 3.0
  reverse: 0.0
  closed_loop: ''
  closed_loop_share: 0.0
encoder:
  kind: correlation
  image_size: 64
  patch_size: 8
  width: 128
  depth: 2
  stem_blocks: 0
  soft_matches: true
  heads: 4
  in_chans: 6
  weights: ''
  frozen: false
pretrain:
  objective: relative_pose
  mask_ratio: 0.75
  decoder_width: 128
  decoder_depth: 1
  cross_view_layers: 0
  cross_view_width: 128
  cross_view_heads: 4
  cross_view_ffn: 512
train:
  out: runs/ship/demo/encoder
  epochs: 10
  max_steps: 12000
  max_minutes: 0.0
  batch_size: 64
  lr: 0.001
  min_lr_ratio: 0.05
  warmup_fraction: 0.02
  optimizer: adamw
  weight_decay: 0.01
  grad_clip: 1.0
  workers: 0
  amp: true
  seed: 1
  log_every: 10
  eval_every: 0
  checkpoint_every: 500
  snapshot_every: 0
  resume: true
  overwrite: false
  bad_frame_budget: 10
