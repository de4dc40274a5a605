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
    goal_weights: src/lwmnav/pretrained/sim-encoder/encoder.safetensors
    goal_kind: correlation
    goal_soft_matches: true
    width: 128
    layers: 4
    heads: 4
    ffn: 512
    dropout: 0.0
  horizon: 8
  unet_dims:
  - 64
  - 128
  - 256
  kernel_size: 5
  groups: 8
  step_embed: 128
  diffusion_steps: 10
  beta_schedule: squaredcos_cap_v2
  distance_hidden: 64
  action_scale: 0.2
  delta_min:
  - -2.5
  - -4.0
  delta_max:
  - 5.0
  - 4.0
loss:
  distance_weight: 0.01
  goal_mask_prob: 0.5
train:
  out: runs/ship/nomad
  epochs: 20
  max_steps: 1000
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
  checkpoint_every: 200
  snapshot_every: 0
  resume: true
  overwrite: false
  bad_frame_budget: 10
