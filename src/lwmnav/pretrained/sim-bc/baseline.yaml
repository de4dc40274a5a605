kind: bc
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
  hidden: 256
  mlp_layers: 2
  action_scale: 0.2
