# NWM scaled down to a CPU (design.md §4): a 4-block CDiT (width 128, ~2 M parameters against NWM's
# 1 B) generating 64 px frames as 8×8 patches (64 tokens, the token count of the other 64 px
# models), one context frame, conditioned on diffusion step, target waypoint and time offset.
# Frames are generated in pixel space: there is no VAE at this size.
data:
  stride: 1
model:
  image_size: 64
  patch_size: 8
  width: 128
  depth: 4
  heads: 4
  ffn: 512
  horizon: 16              # the tiny LWM's H: offsets 1..16 trained, the same 64 candidates scored
  train_timesteps: 1000    # DiT/NWM's schedule
  beta_schedule: linear
  sampling_steps: 5        # DDIM steps per generated frame: scoring one sample costs
                           # 64 candidates × 4 scored steps × 5 = 1280 network passes
  score_every: 4           # generate steps 4, 8, 12, 16; the others score −inf
  score_chunk: 128
  seed: 0
  # The paper ranks by LPIPS, which is not available here. With
  #   --model.distance-encoder.weights RUN/encoder.safetensors
  # (the encoder DINO-WM uses; fields below must match it) the distance is the MSE of its
  # mean-pooled tokens; without it, pixel MSE.
  distance: auto
  distance_encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4, frozen: true}
train:
  # Throughput not measured here (the machine was busy); max_minutes bounds the run. A diffusion
  # model this short-trained generates blurry frames: it is the structure that is compared.
  epochs: 20
  max_steps: 4000
  max_minutes: 20
  batch_size: 32
  lr: 3.0e-4
  weight_decay: 0.0        # DiT trains without weight decay
  warmup_fraction: 0.05
  workers: 1
  checkpoint_every: 500
