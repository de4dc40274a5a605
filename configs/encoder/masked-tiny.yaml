# Masked image modelling of the 3-channel CPU encoder (the `tiny` encoder; DINO-WM's frozen
# encoder on the simulator, design.md §4). Frames of both training halves, no poses.
encoder: {kind: conv, image_size: 64, patch_size: 8, width: 128, depth: 2, heads: 4, in_chans: 3}
pretrain: {objective: masked_image, mask_ratio: 0.75, decoder_width: 128, decoder_depth: 1}
train:
  epochs: 4
  max_steps: 3000
  max_minutes: 6
  batch_size: 64
  lr: 1.0e-3
  warmup_fraction: 0.05
  workers: 1
  checkpoint_every: 500
