# Tiny simulator dataset for tests and smoke runs: 2 small worlds, 2 short trajectories each
# (~16 keyframes per trajectory at 32x32). Generates in a few seconds on one core.
worlds: 2
trajectories: 2
length_m: 3.0
image_size: [32, 32]
seed: 0
workers: 1
progress: false
world:
  min_rooms: 2
  max_rooms: 3
