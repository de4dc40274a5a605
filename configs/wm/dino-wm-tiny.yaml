# DINO-WM at CPU size (design.md §4). The encoder is the frozen 3-channel conv encoder that
# `lwmnav train encoder` pretrains (masked image modelling) for configs/wm/tiny.yaml: 64 px,
# patch 8, so 64 tokens of width 128 per frame. Name its file with
#   --model.encoder.weights RUN/encoder.safetensors
# and keep the encoder fields below equal to the pretrained encoder's (the weights must fit).
data:
  stride: 1
model:
  encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4, frozen: true}
  width: 128
  depth: 3                 # predictor layers: the size of the tiny LWM's predictor
  heads: 4
  ffn: 512
  history: 2               # DINO-WM uses 3; 2 frames (128 tokens) keep the 16-step rollout of
                           # 64 candidates affordable on 2 cores and still train 1- and 2-frame contexts
  action_dim: 16           # DINO-WM: 10; a little wider for the 3 pose components of a move
  horizon: 16              # the tiny LWM's H, so both are scored on the same 64 candidates
  chunk_size: 256          # sequences per rollout pass: 256 × 128 tokens × width 128 fits easily
train:
  # Throughput not measured here (the machine was busy); a step is lighter than the tiny LWM's
  # (no counterfactuals, the encoder runs without gradients), which ran 33.6 samples/s.
  # max_minutes bounds the run whatever the speed.
  epochs: 10
  max_steps: 3000
  max_minutes: 20
  batch_size: 16
  lr: 3.0e-4
  warmup_fraction: 0.05
  workers: 1
  checkpoint_every: 500
