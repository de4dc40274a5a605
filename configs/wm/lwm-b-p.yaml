# LWM-B-P (paper sizes): LWM-B with goal prompting through CroCo's own cross-view decoder:
# observation tokens self-attend, then cross-attend to the goal image's tokens, with the
# pretrained decoder of the weights file (--model.encoder.weights /path/to/CroCo_V2_ViTBase_BaseDecoder.pth:
# 768 wide, 12 blocks, ViT-B + decoder ≈ 200M parameters, the paper's 217M with predictor and
# discriminator; CroCo_V2_ViTBase_SmallDecoder.pth gives a 512-wide, 8-block decoder). The
# decoder's size comes from the file's croco_kwargs (`cross_view_layers` is not used), and it
# always trains; --model.encoder.frozen true keeps only the encoder fixed. Without a weights
# file the model starts from random weights (Base decoder).
data:
  counterfactuals: 15
  goals_per_obs: 1         # the goal is in the encoder: each goal needs its own pass
  crop_aspect: 1.3333333333
model:
  encoder: {kind: croco_v2_base, image_size: 224, patch_size: 16, frozen: false}
  goal_prompting: cross_view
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
