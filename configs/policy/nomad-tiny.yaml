# NoMaD at CPU size: the BC context encoder (conv stem at 64 px, 4 layers) with goal masking
# (p = 0.5 during training), a 1D conditional U-Net (64/128/256 channels, FiLM on context and
# diffusion step) denoising the next 8 increments with DDPM, 10 steps, squared-cosine schedule,
# plus the temporal-distance head.
data:
  gap_min: 1
  gap_max: 20              # NoMaD: goals up to 20 keyframes ahead
model:
  context:
    encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4}
    width: 128
    layers: 4
    heads: 4
    ffn: 512
  horizon: 8
  unet_dims: [64, 128, 256]
  kernel_size: 5
  groups: 8
  step_embed: 128
  diffusion_steps: 10
  beta_schedule: squaredcos_cap_v2
loss:
  distance_weight: 0.01
  goal_mask_prob: 0.5      # NoMaD: half the samples train the exploration (goal-free) mode
train:
  # ~10 min on 2 cores: measured 37 samples/s (loader worker + 1 torch thread, on a machine
  # shared with another training job; 460 samples of 64 px synthetic data). 700 × 32 samples.
  epochs: 20
  max_steps: 700
  max_minutes: 15
  batch_size: 32
  lr: 5.0e-4
  warmup_fraction: 0.05
  workers: 1
  checkpoint_every: 500
