name: sim-lwm-policy
model: LWM token policy after GRPO in the world model (STOP token)
storage: float16 (trained in float32; loaded back into float32, parity in metrics.json)
training:
  command: 'SEEDS="1 0" ENCODER_STEPS=12000 bash docs/results/pretrained/ship.sh (seed 1 chosen in training worlds: runs/ship/selection.json)'
  demo_command: lwmnav demo --out runs/ship/demo --encoder-steps 12000 --steps-only True
  stage: 'STOP pseudo-labels of 6000 half-B pairs by sim-lwm (label), LWM policy (train policy, configs/policy/lwm-tiny.yaml,
    2000 steps, encoder from sim-encoder), then GRPO in sim-lwm (train grpo: 120 steps of 8 pairs x 8 sequences, lr 5e-05);
    this folder is the policy after GRPO'
  commit: 2fdae84
  demo_commit: fa9a9b1
  seed: 0
  steps: 120
  total_steps: 120
  stopped_early: false
  wall_minutes: 10.0
  samples_per_second: 1.5968575771300528
  machine: '2-core CPU, 1 sitting (steps 0-120: 10.0 min, 1 torch thread; its speed varies about 2x with the load, the day
    and the CPU type: wall times are indicative)'
  sittings:
  - first_step: 0
    last_step: 120
    seconds: 601.2
    started: '2026-12-25T11:35:14Z'
    torch_threads: 1
    processes: 1
    commit: 2fdae84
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
    float16: 107
    kept: 0
honesty: 'The demo''s own models: one training seed on a CPU budget (a recipe that trains several chooses one in training
  worlds, never on the benchmark''s episodes), trained on the embedded simulator only; not tuned models. What they reach is
  in metrics.json, each number with what it was measured on.'
