# Parameters of the ROS 1 nodes (docs/guides/ros.md), loaded by src/lwmnav/ros/launch/navigate.launch.
# Topics default to NoMaD's deployment (its topic_names.py); cmd_vel to the usual /cmd_vel.
navigate:
  camera_topic: /usb_cam/image_raw       # sensor_msgs/Image; a topic ending in /compressed is a CompressedImage
  goal_topic: ""                         # sensor_msgs/Image that replaces the goal while running ("": none)
  bumper_topic: ""                       # std_msgs/Float32 bearing (rad, left positive; NaN clear): adds the bumper reflex
  waypoint_topic: /waypoint              # std_msgs/Float32MultiArray [x, y, cos yaw, sin yaw], NoMaD's
  path_topic: /lwmnav/path               # nav_msgs/Path, every waypoint of the answer, for RViz
  reached_goal_topic: /topoplan/reached_goal  # std_msgs/Bool, the navigator's own STOP
  frame_id: base_link                    # the Path's frame: the robot's
  rate_hz: 4.0                           # control steps per second
  camera_timeout_s: 1.0                  # an older camera image holds the robot
  waypoint_index: 1                      # the answer's waypoint that goes on /waypoint
  bumper_timeout_s: 0.5                  # an older bumper reading counts as clear
  threads: 1                             # onnxruntime intra-op threads
  escape_deg: 110.0                      # the bumper reflex's escape (lwmnav.navigate.reflex)
  escape_m: 0.4

controller:
  waypoint_topic: /waypoint
  reached_goal_topic: /topoplan/reached_goal
  cmd_vel_topic: /cmd_vel                # geometry_msgs/Twist
  rate_hz: 10.0
  max_linear: 0.5                        # m/s (the benchmark's max_speed_mps)
  max_angular: 1.5                       # rad/s (the benchmark's max_turn_rate)
  heading_gain: 2.0                      # rad/s per rad of heading error
  speed_gain: 1.5                        # m/s per m to the waypoint
  turn_in_place_deg: 60.0                # turn in place above this heading error
  tolerance_m: 0.1                       # a waypoint this close is reached: zero velocity
  waypoint_timeout_s: 1.0                # an older waypoint: zero velocity
