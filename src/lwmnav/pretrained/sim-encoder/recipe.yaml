name: sim-encoder
model: pose-pretrained encoder (conv, 64 px, early-fused observation + goal) with its relative-pose head
storage: float16 (trained in float32; loaded back into float32, parity in metrics.json)
training:
  command: lwmnav demo --steps-only true
  stage: encoder pretraining (train encoder, configs/encoder/pose-tiny.yaml with the world model's encoder architecture, in_chans
    6)
  commit: 80a169a
  seed: 0
  steps: 1100
  total_steps: 1100
  stopped_early: false
  wall_minutes: 6.3
  samples_per_second: 186.030451780749
  machine: 2-core CPU, one torch thread, beside other jobs
data: 'runs/demo/data: `lwmnav sim generate` as the demo runs it (configs/sim/default.yaml, seed 0): 32 training worlds x
  8 trajectories x 40 m, 64 px, keyframes every 0.2 m; split by trajectory (seed 0): test 13, half A and half B the rest'
config: 'config.yaml beside this file: the whole run''s settings as training saved them'
resume: Every stage checkpoints and resumes (the demo continues an interrupted run stage by stage, a training stage from its
  checkpoint); the demo ran in four sittings that resumed one another (docs/results/imagenav/README.md), each stage to its
  step count. The wall time is the stage's own, as its summary.json measured it.
packaged:
  command: python -m lwmnav.pretrained.build --demo runs/demo --nomad runs/nomad
  commit: 7b64364
  tensors:
    float16: 84
    kept: 0
honesty: 'The demo''s own models: one training seed on a CPU budget, trained on the embedded simulator only; not tuned models,
  and none of issue #37''s quality targets is claimed.'
