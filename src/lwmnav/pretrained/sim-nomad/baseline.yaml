kind: nomad
model:
  context:
    encoder:
      kind: conv
      image_size: 64
      patch_size: 8
      width: 128
      depth: 2
      stem_blocks: 0
      soft_matches: false
      heads: 4
      in_chans: 3
      weights: ''
      frozen: false
    goal_weights: ''
    goal_kind: correlation
    goal_soft_matches: true
    width: 128
    layers: 4
    heads: 4
    ffn: 512
    dropout: 0.0
  horizon: 8
  unet_dims:
  - 64
  - 128
  - 256
  kernel_size: 5
  groups: 8
  step_embed: 128
  diffusion_steps: 10
  beta_schedule: squaredcos_cap_v2
  distance_hidden: 64
  action_scale: 0.2
  delta_min:
  - -2.5
  - -4.0
  delta_max:
  - 5.0
  - 4.0
