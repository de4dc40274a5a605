# The demo dataset seen through a wide-angle camera (120° horizontal and vertical at 64x64),
# as ViNT and NoMaD deploy with fisheye cameras: the goal stays in view when the robot turns
# off its line, and walls beside it are seen. `lwmnav demo --sim-preset configs/sim/wide.yaml`.
# Everything else is the demo's preset. Measured against it in docs/results/wide-camera/README.md.
extends: default.yaml
fov_deg: 120.0
