data:
  dataset: runs/ship/demo/data
  gap_min: 1
  gap_max: 20
  stride: 1
  crop_aspect: 0.0
  mirror: 0.5
model:
  context:
    encoder:
      kind: conv
      image_size: 64
      patch_size: 8
      width: 128
      depth: 2
      stem_blocks: 0
      soft_matches: false
      heads: 4
      in_chans: 3
      weights: ''
      frozen: false
    goal_weights: runs/ship/demo/encoder/encoder.safetensors
    goal_kind: correlation
    goal_soft_matches: true
    width: 128
    layers: 4
    heads: 4
    ffn: 512
    dropout: 0.0
  horizon: 8
  hidden: 256
  mlp_layers: 2
  action_scale: 0.2
loss:
  distance_weight: 0.01
train:
  out: runs/ship/demo/bc
  epochs: 20
  max_steps: 600
  max_minutes: 0.0
  batch_size: 32
  lr: 0.0005
  min_lr_ratio: 0.05
  warmup_fraction: 0.05
  optimizer: adamw
  weight_decay: 0.01
  grad_clip: 1.0
  workers: 1
  amp: true
  seed: 0
  log_every: 10
  eval_every: 0
  checkpoint_every: 500
  snapshot_every: 0
  resume: false
  overwrite: false
  bad_frame_budget: 10
