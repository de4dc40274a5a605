# LWM-S (paper sizes): DINOv2-small encoder at 224 px from a local weights file
# (--model.encoder.weights /path/to/dinov2_vits14_pretrain.pth), 6-layer predictor,
# 4-layer discriminator, width 384, FFN 2048, H = 63; Adam, batch 8, lr 5e-5, 5 of 50 epochs warm-up.
data:
  counterfactuals: 15
  goals_per_obs: 4
  crop_aspect: 1.3333333333
model:
  encoder: {kind: dinov2_small, image_size: 224, frozen: false}
  goal_prompting: none
  width: 384
  horizon: 63
  predictor_layers: 6
  discriminator_layers: 4
  heads: 6
  ffn: 2048
loss: {kind: mse_log}
train:
  epochs: 50
  batch_size: 8
  lr: 5.0e-5
  warmup_fraction: 0.1
  optimizer: adam
  weight_decay: 0.0
  workers: 4
