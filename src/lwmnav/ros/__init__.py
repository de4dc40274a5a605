"""Running an exported navigator as a ROS node (``docs/guides/ros.md``).

The logic lives in ROS-free modules that numpy, pillow and onnxruntime serve alone, so that
they are unit-tested without ROS and a ROS 2 adapter would be one more thin file:

* :mod:`lwmnav.ros.convert`: ``sensor_msgs/Image`` / ``CompressedImage`` fields → uint8 RGB
  arrays, waypoints → NoMaD's ``/waypoint`` layout and ``nav_msgs/Path`` poses;
* :mod:`lwmnav.ros.watchdog`: the stale-input watchdog, the control rate and log de-duplication;
* :mod:`lwmnav.ros.core`: the navigator node's control step (camera and goal in → waypoints,
  reached-goal out), holding still with a stated reason on any bad input;
* :mod:`lwmnav.ros.controller`: waypoint → (v, ω), the benchmark's controller law with
  max speeds and stops.

:mod:`lwmnav.ros.ros1` is the rospy adapter (the only module importing rospy). None of them
imports torch.
"""
