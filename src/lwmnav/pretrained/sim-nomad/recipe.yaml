name: sim-nomad
model: NoMaD baseline (goal-masked diffusion policy, 8 waypoints) with its distance head's arrival rule
storage: float16 (trained in float32; loaded back into float32, parity in metrics.json)
training:
  command: lwmnav train nomad --config configs/policy/nomad-tiny.yaml --data.dataset runs/ship/demo/data --data.mirror 0.5
    --model.context.goal-weights src/lwmnav/pretrained/sim-encoder/encoder.safetensors --model.context.goal-kind correlation
    --model.context.goal-soft-matches true --train.out runs/ship/nomad --train.max-steps 1000 --train.max-minutes 0 --train.seed
    0 --train.checkpoint-every 200; then lwmnav calibrate arrival --run runs/ship/nomad --dataset runs/ship/demo/data
  stage: NoMaD on the demo's dataset (half A's true actions), its goal encoder from sim-encoder as BC's (correlation with
    soft matches); mirror 0.5 as BC and the LWM models
  commit: 3c6a0c7
  seed: 0
  steps: 1000
  total_steps: 1000
  stopped_early: false
  wall_minutes: 39.1
  samples_per_second: 14.169799128926545
  machine: '2-core CPU, 2 sittings (steps 0-40: 3.0 min, 1 torch thread; steps 40-1000: 36.1 min, 1 torch thread, AMD EPYC
    (family 23, model 1, avx2); its speed varies about 2x with the load, the day and the CPU type: wall times are indicative)'
  sittings:
  - first_step: 0
    last_step: 40
    seconds: 181.0
    started: '2026-12-25T13:04:43Z'
    torch_threads: 1
    processes: 1
    commit: d9957d7
  - first_step: 40
    last_step: 1000
    seconds: 2168.0
    started: '2026-12-25T14:58:45Z'
    torch_threads: 1
    processes: 1
    commit: 3c6a0c7
    cpu: AMD EPYC (family 23, model 1, avx2)
data: 'runs/demo/data: `lwmnav sim generate` as the demo runs it (seed 0): 32 training worlds x 8 trajectories x 40 m, 64
  px, keyframes every 0.2 m; split by trajectory (seed 0): test 13, half A 122, half B 121'
config: 'config.yaml beside this file: the whole run''s settings as training saved them'
resume: To its step count; it checkpoints every 200 steps and `--train.resume` continues an interrupted run from there (training.sittings
  lists each sitting). The wall time is the trainer's own (summary.json), over every sitting; the arrival calibration took
  1-2 min more.
packaged:
  command: python -m lwmnav.pretrained.build --demo runs/ship/demo --nomad runs/ship/nomad --only sim-nomad
  commit: c73b7f7
  tensors:
    float16: 292
    kept: 0
honesty: 'The demo''s own models: one training seed on a CPU budget (a recipe that trains several chooses one in training
  worlds, never on the benchmark''s episodes), trained on the embedded simulator only; not tuned models. What they reach is
  in metrics.json, each number with what it was measured on.'
