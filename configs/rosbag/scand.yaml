# SCAND (Karnan et al., 2022): ROS 1 bags of a Jackal and a Spot on the UT Austin campus.
# Topics and spacing as NoMaD's process_bags_config.yaml / data_config.yaml (scand): the
# first listed topic a bag has is used, so the bags of both robots convert (the Spot's
# odometry is /odom, the Jackal's /jackal_velocity_controller/odom).
# lwmnav data convert rosbag --config configs/rosbag/scand.yaml --input SCAND_BAGS/ --out data/scand --workers 4
preset: scand
image_topic: [/image_raw/compressed, /camera/rgb/image_raw/compressed]
odom_topic: [/odom, /jackal_velocity_controller/odom]
sample_rate: 4.0
yaw_offset: 0.0
crop_aspect: 1.3333333333333333   # NoMaD's process_scand_img: centre crop to 4:3, resize to 160x120
image_size: [160, 120]
metric_waypoint_spacing: 0.38     # NoMaD's measured spacing at 4 Hz
