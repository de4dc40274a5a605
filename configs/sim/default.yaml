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
