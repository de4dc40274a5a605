name: sim-encoder
model: pose-pretrained encoder (correlation with soft matches, 64 px, early-fused observation + goal) with its relative-pose
  head
storage: float16 (trained in float32; loaded back into float32, parity in metrics.json)
training:
  command: lwmnav demo --out runs/demo-6000 --encoder-steps 6000 --steps-only True
  stage: encoder pretraining (train encoder, configs/encoder/pose-tiny.yaml, --encoder-steps 6000 with the world model's encoder
    architecture, correlation with soft matches, in_chans 6)
  commit: 8feb41a
  demo_commit: 5ad8b20
  seed: 0
  steps: 6000
  total_steps: 6000
  stopped_early: false
  wall_minutes: 23.4
  samples_per_second: 227.79223657905973
  machine: '2-core CPU, one torch thread (its speed varies about 2x with the load and the day: wall times are indicative)'
data: 'runs/demo/data: `lwmnav sim generate` as the demo runs it (configs/sim/default.yaml, seed 0): 32 training worlds x
  8 trajectories x 40 m, 64 px, keyframes every 0.2 m; split by trajectory (seed 0): test 13, half A and half B the rest'
config: 'config.yaml beside this file: the whole run''s settings as training saved them'
resume: 'Every stage checkpoints and resumes (the demo continues an interrupted run stage by stage, a training stage from
  its checkpoint), each stage to its step count (--steps-only). The wall time is the stage''s own, as its summary.json measured
  it; the commit is the one the stage''s own summary.json records (the code its training ran; demo_commit, when it differs,
  is the one checked out when the demo''s last sitting started: the report says which stages an earlier sitting had trained).'
packaged:
  command: python -m lwmnav.pretrained.build --demo runs/demo-6000 --nomad runs/nomad-soft --only sim-encoder sim-lwm sim-lwm-policy
    sim-bc
  commit: 546bd09
  tensors:
    float16: 94
    kept: 0
honesty: 'The demo''s own models: one training seed on a CPU budget, trained on the embedded simulator only; not tuned models,
  and none of issue #37''s quality targets is claimed.'
