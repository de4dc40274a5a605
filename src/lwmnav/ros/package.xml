<?xml version="1.0"?>
<!-- Makes this folder the ROS package "lwmnav", so that roslaunch finds the nodes in scripts/
     (ROS_PACKAGE_PATH must include it: docs/guides/ros.md). The nodes are Python installed with
     lwmnav itself; nothing here is built by catkin. -->
<package format="2">
  <name>lwmnav</name>
  <version>0.1.0</version>
  <description>Visual navigation with latent world models: an exported navigator and its waypoint controller as ROS 1 nodes.</description>
  <maintainer email="lwmnav@example.org">lwmnav</maintainer>
  <license>MIT</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
</package>
