# TartanDrive (Triest et al., 2022): ROS 1 bags of an off-road ATV.
# Topics, yaw offset (NoMaD's ang_offset: pi/2 added to the odometry yaw) and spacing as
# NoMaD's process_bags_config.yaml / data_config.yaml (tartan_drive). NoMaD resizes the
# frames to 160x120 without cropping, squashing the wide picture; here they are
# centre-cropped to 4:3 first.
# lwmnav data convert rosbag --config configs/rosbag/tartandrive.yaml --input TARTAN_BAGS/ --out data/tartan_drive
preset: tartan_drive
image_topic: [/multisense/left/image_rect_color]   # sensor_msgs/Image, its `encoding` decides the channel order
odom_topic: [/odometry/filtered_odom]
sample_rate: 4.0
yaw_offset: 1.5707963267948966
crop_aspect: 1.3333333333333333
image_size: [160, 120]
metric_waypoint_spacing: 0.72
