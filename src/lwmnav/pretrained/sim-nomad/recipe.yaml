name: sim-nomad
model: NoMaD baseline (goal-masked diffusion policy, 8 waypoints) with its distance head's arrival rule
storage: float16 (trained in float32; loaded back into float32, parity in metrics.json)
training:
  command: lwmnav train nomad --config configs/policy/nomad-tiny.yaml --data.dataset runs/demo-6000/data --data.mirror 0.5
    --model.context.goal-weights src/lwmnav/pretrained/sim-encoder/encoder.safetensors --model.context.goal-kind correlation
    --model.context.goal-soft-matches true --train.out runs/nomad-6000 --train.max-steps 1000 --train.max-minutes 0 --train.seed
    0 --train.checkpoint-every 200; then lwmnav calibrate arrival --run runs/nomad-6000 --dataset runs/demo-6000/data
  stage: NoMaD on the demo's dataset (half A's true actions), its goal encoder from sim-encoder as BC's (correlation with
    soft matches); mirror 0.5 as BC and the LWM models
  commit: f820f3c
  seed: 0
  steps: 1000
  total_steps: 1000
  stopped_early: false
  wall_minutes: 9.6
  samples_per_second: 55.506772966444856
  machine: '2-core CPU, torch''s default threads (both cores; its speed varies about 2x with the load and the day: wall times
    are indicative)'
data: 'runs/demo/data: `lwmnav sim generate` as the demo runs it (configs/sim/default.yaml, seed 0): 32 training worlds x
  8 trajectories x 40 m, 64 px, keyframes every 0.2 m; split by trajectory (seed 0): test 13, half A and half B the rest'
config: 'config.yaml beside this file: the whole run''s settings as training saved them'
resume: One sitting, to its step count; it checkpoints every 200 steps and `--train.resume` continues an interrupted run from
  there. The wall time is the trainer's own (summary.json); the arrival calibration took about 1 min more.
packaged:
  command: python -m lwmnav.pretrained.build --demo runs/demo-6000 --nomad runs/nomad-6000 --only sim-nomad
  commit: 8466e14
  tensors:
    float16: 292
    kept: 0
honesty: 'The demo''s own models: one training seed on a CPU budget, trained on the embedded simulator only; not tuned models,
  and none of issue #37''s quality targets is claimed.'
