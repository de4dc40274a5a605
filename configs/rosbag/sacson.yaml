# SACSoN / HuRoN (Hirose et al., 2023): ROS bags of a robot with a fisheye camera navigating among people.
# Topics and spacing as NoMaD's process_bags_config.yaml / data_config.yaml (sacson).
# NoMaD's process_sacson_img keeps the fisheye frame whole (no crop, no resize); so does this
# preset, and the training loader resizes (set crop_aspect / image_size to store smaller frames).
# lwmnav data convert rosbag --config configs/rosbag/sacson.yaml --input SACSON_BAGS/ --out data/sacson
preset: sacson
image_topic: [/fisheye_image/compressed]
odom_topic: [/odometry]
sample_rate: 4.0
yaw_offset: 0.0
crop_aspect: 0.0
image_size: null
metric_waypoint_spacing: 0.255
