data:
  labels: runs/demo/labels/labels_train_b.safetensors
  dataset: runs/demo/data
  mirror: 0.5
model:
  encoder:
    kind: conv
    image_size: 64
    patch_size: 8
    width: 128
    depth: 2
    stem_blocks: 0
    heads: 4
    in_chans: 6
    weights: runs/demo/encoder/encoder.safetensors
    frozen: false
  goal_input: early_fusion
  num_actions: 64
  horizon: 16
  width: 128
  layers: 3
  heads: 4
  ffn: 512
  dropout: 0.0
  context_frames: 3
  context_stride: 2
train:
  out: runs/context/policy-k3
  epochs: 10
  max_steps: 2000
  max_minutes: 0.0
  batch_size: 24
  lr: 0.0003
  min_lr_ratio: 0.05
  warmup_fraction: 0.1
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
