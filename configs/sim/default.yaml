# The demo's simulator dataset: 32 training worlds explored RECON-style at 64x64.
# 32 worlds x 8 trajectories x 40 m = 51 456 keyframes, ~200 MB on disk. Measured on the
# 2-core dev machine: 75 s in one process (685 keyframes/s); with 2 workers ~45 s (they scale
# ~1.95x once started; start-up costs ~1 s).
# benchmarks/bench_sim_generate.py measures the rate on yours.
worlds: 32
trajectories: 8
length_m: 40.0
image_size: [64, 64]
seed: 0
held_out: false
workers: 2
keyframe_spacing_m: 0.2
camera_height_m: 0.5
fov_deg: 90.0
robot_radius_m: 0.25
# Contacts and recoveries (SPEC §9), as RECON's robot bumps into things: half the legs drive
# into a wall or landmark ahead, touch it, back up 0.4 m and turn away; 30 % are driven with
# 3x the steering noise while the controller keeps correcting (DART). Every keyframe carries
# the `collision` flag. Measured on world 0: 29 contact keyframes and 56 keyframes within
# 0.1 m of an obstacle per 1 608, against 0 and 0 without (8 trajectories of 40 m).
# A bump leg then keeps pushing for 0.2-1.2 m, sliding along the obstacle, before it backs up:
# the benchmark's robot slides on contact, and its failures end in that state (contacts.md:
# the planner's share of steps in contact 53.5 -> 43.5 % over 200 episodes).
explore:
  bump_share: 0.5
  perturb_share: 0.3
  bump_slide_m: [0.2, 1.2]
