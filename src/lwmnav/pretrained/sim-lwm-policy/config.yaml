policy: runs/ship/demo/policy
reward_model: runs/ship/demo/wm
data:
  dataset: runs/ship/demo/data
  split: train_b
  gap_min: 1
  gap_max: 16
  stride: 1
grpo:
  group_size: 8
  temperature: 1.0
  clip_eps: 0.2
  kl_beta: 0.01
  stop_reward: 1.0
eval:
  samples: 128
train:
  out: runs/ship/demo/policy-grpo
  epochs: 1
  max_steps: 120
  max_minutes: 0.0
  batch_size: 8
  lr: 5.0e-05
  min_lr_ratio: 0.05
  warmup_fraction: 0.0
  optimizer: adamw
  weight_decay: 0.01
  grad_clip: 1.0
  workers: 1
  amp: true
  seed: 0
  log_every: 10
  eval_every: 25
  checkpoint_every: 500
  snapshot_every: 0
  resume: false
  overwrite: false
  bad_frame_budget: 10
