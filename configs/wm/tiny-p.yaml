# tiny with goal prompting by early fusion: observation and goal stacked into one 6-channel
# encoder (as GNM/NoMaD's goal encoder), the form that learns fastest from scratch on a CPU.
# Start it from a pose-pretrained encoder (`lwmnav train encoder --config
# configs/encoder/pose-tiny.yaml`, then `--model.encoder.weights RUN/encoder.safetensors`), as
# the demo does: 5 + 10 min give PE 0.81 m / ACC3 54 % against 0.91 m / 35 % for 14 min from
# scratch (docs/results/world-model/README.md).
data:
  counterfactuals: 15
  goals_per_obs: 1         # the goal is in the encoder: each goal needs its own pass
  mirror: 0.5              # half the samples flipped left-right, every sequence's y and yaw negated (exact: labels unchanged)
model:
  encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4}
  goal_prompting: early_fusion
  width: 128
  horizon: 16
  predictor_layers: 3
  discriminator_layers: 2
  heads: 4
  ffn: 512
  # The contact event head (design.md §9), trained on the collision flags of the demo's dataset;
  # plans and the GRPO reward maximise C + 1.0 * log(1 - p + 0.001).
  event_head: true
  contact_weight: 1.0
loss: {kind: mse_log, event_weight: 1.0}
train:
  # ~25 min on 2 cores: measured 49 samples/s with the loader on the demo dataset
  epochs: 8
  max_steps: 4500
  max_minutes: 30
  batch_size: 16
  lr: 3.0e-4
  warmup_fraction: 0.05
  workers: 1
  checkpoint_every: 500
