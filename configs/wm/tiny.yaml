# CPU default: from-scratch conv-stem encoder at 64 px, goal only in the discriminator.
data:
  counterfactuals: 15      # M = 16
  goals_per_obs: 2         # one prediction pass serves both goals
model:
  encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4}
  goal_prompting: none
  width: 128
  horizon: 16
  predictor_layers: 3
  discriminator_layers: 2
  heads: 4
  ffn: 512
loss: {kind: mse_log}
train:
  # ~25 min on 2 cores: measured 33.6 samples/s (2 goals each) with the loader on the demo dataset
  epochs: 8
  max_steps: 3000
  max_minutes: 30
  batch_size: 16
  lr: 3.0e-4
  warmup_fraction: 0.05
  workers: 1
  checkpoint_every: 500
