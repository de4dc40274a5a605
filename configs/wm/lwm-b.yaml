# LWM-B (paper sizes): CroCo-v2 ViT-B/16 encoder at 224 px with weights from a local official file
# (--model.encoder.weights /path/to/CroCo_V2_ViTBase_BaseDecoder.pth; the SmallDecoder release works
# as well: only its encoder is kept), the goal only in the discriminator; 6-layer predictor,
# 4-layer discriminator, width 384, FFN 2048, H = 63; Adam, batch 8, lr 5e-5, 5 of 50 epochs warm-up.
# The paper trains end to end; --model.encoder.frozen true keeps the encoder fixed.
data:
  counterfactuals: 15
  goals_per_obs: 4         # the goal is not in the encoder: one prediction pass serves 4 goals
  crop_aspect: 1.3333333333
model:
  encoder: {kind: croco_v2_base, image_size: 224, patch_size: 16, frozen: false}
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
