name: sim-encoder
model: pose-pretrained encoder (correlation with soft matches, 64 px, early-fused observation + goal) with its relative-pose
  head
storage: float16 (trained in float32; loaded back into float32, parity in metrics.json)
training:
  command: 'SEEDS="1 0" ENCODER_STEPS=12000 bash docs/results/pretrained/ship.sh (seed 1 chosen in training worlds: runs/ship/selection.json)'
  demo_command: lwmnav demo --out runs/ship/demo --encoder-steps 12000 --steps-only True
  stage: encoder pretraining (train encoder, configs/encoder/pose-tiny.yaml, --encoder-steps 12000 with the world model's
    encoder architecture, correlation with soft matches, in_chans 6)
  commit: 84f4879
  demo_commit: fa9a9b1
  seed: 1
  steps: 12000
  total_steps: 12000
  stopped_early: false
  wall_minutes: 106.9
  samples_per_second: 54.90287232675245
  machine: '2-core CPU, 2 sittings (steps 0-6500: time not recorded; steps 6500-12000: 106.9 min, 1 torch thread; its speed
    varies about 2x with the load, the day and the CPU type: wall times are indicative)'
  sittings:
  - first_step: 0
    last_step: 6500
    seconds: null
  - first_step: 6500
    last_step: 12000
    seconds: 6411.3
    started: '2026-12-25T05:53:33Z'
    torch_threads: 1
    processes: 1
    commit: 84f4879
data: 'runs/demo/data: `lwmnav sim generate` as the demo runs it (seed 0): 32 training worlds x 8 trajectories x 40 m, 64
  px, keyframes every 0.2 m; split by trajectory (seed 0): test 13, half A 122, half B 121'
config: 'config.yaml beside this file: the whole run''s settings as training saved them'
resume: 'Every stage checkpoints and resumes (the demo continues an interrupted run stage by stage, a training stage from
  its checkpoint), each stage to its step count (--steps-only). The wall time is the stage''s own, as its summary.json measured
  it; the commit is the one the stage''s own summary.json records (the code its training ran; demo_commit, when it differs,
  is the one checked out when the demo''s last sitting started: the report says which stages an earlier sitting had trained).'
packaged:
  command: python -m lwmnav.pretrained.build --demo runs/ship/demo --nomad runs/ship/nomad --only sim-encoder sim-lwm sim-lwm-policy
    sim-bc
  commit: c73b7f7
  tensors:
    float16: 94
    kept: 0
honesty: 'The demo''s own models: one training seed on a CPU budget (a recipe that trains several chooses one in training
  worlds, never on the benchmark''s episodes), trained on the embedded simulator only; not tuned models. What they reach is
  in metrics.json, each number with what it was measured on.'
