# The LWM token policy at CPU size: the tiny-p world model's early-fusion conv encoder and a
# 3-layer decoder (paper: 6 layers, width 384). Trained on a labels file from `lwmnav label`.
data:
  mirror: 0.5              # half the pairs flipped left-right, the label path mirrored and tokenised again
model:
  encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4, in_chans: 6}
  goal_input: early_fusion
  num_actions: 64
  horizon: 16
  stop_token: true         # the empty sequence is STOP, labelled where the world model places the goal within 1 m
  width: 128
  layers: 3
  heads: 4
  ffn: 512
train:
  # paper: Adam, 40 epochs, batch 24, lr 1e-4, warm-up 4 epochs; a CPU budget needs fewer steps
  epochs: 10
  max_minutes: 15
  batch_size: 24
  lr: 3.0e-4
  warmup_fraction: 0.1
  workers: 1
  checkpoint_every: 500
