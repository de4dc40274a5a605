# BC (ViNT/GNM-like) at CPU size: the world model's conv-stem encoder at 64 px for the
# observation and for the early-fused (observation, goal) pair, 4 context layers, mean pooling,
# MLP → the next 8 waypoints (GNM's cumulated deltas, yaw as cos/sin) + temporal distance.
data:
  gap_min: 1
  gap_max: 20              # GNM/ViNT: goals up to 20 keyframes ahead
  mirror: 0.5              # as the world model and the LWM policy: half the samples flipped left-right
model:
  context:
    encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4}
    width: 128
    layers: 4
    heads: 4
    ffn: 512
  horizon: 8
  hidden: 256
  mlp_layers: 2
loss:
  distance_weight: 0.01    # GNM: 1e-2 on the distance MSE
train:
  # ~10 min on 2 cores: measured 31 samples/s (loader worker + 1 torch thread, on a machine
  # shared with another training job; 460 samples of 64 px synthetic data). 600 × 32 samples.
  epochs: 20
  max_steps: 600
  max_minutes: 15
  batch_size: 32
  lr: 5.0e-4
  warmup_fraction: 0.05
  workers: 1
  checkpoint_every: 500
