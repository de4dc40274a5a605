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
# Contacts and recoveries (design.md §9), as RECON's robot bumps into things: half the legs drive
# into a wall or landmark ahead, touch it, keep pushing for 0.2-1.2 m, sliding along it as the
# benchmark's robot does (its failures end in that state), back up 0.4 m and turn away; 30 %
# are driven with 3x the steering noise while the controller keeps correcting (DART). Every
# keyframe carries the `collision` flag. Measured on world 0 (8 trajectories of 40 m, 1 608
# keyframes): 70 contact keyframes, 29 without the slide, 0 without bumps. Over the whole
# dataset: 2 429 of 51 456. The slide lowered the planner's share of steps in contact from
# 53.5 to 43.5 % over 200 episodes (docs/results/sliding-contacts/README.md).
explore:
  bump_share: 0.5
  perturb_share: 0.3
  bump_slide_m: [0.2, 1.2]
