<?xml version="1.0"?>
<!-- An exported navigator and its waypoint controller (docs/guides/ros.md):
       roslaunch src/lwmnav/ros/launch/navigate.launch model:=lwm.onnx goal_image:=goal.jpg
     Every parameter is in one YAML file (params:=, configs/ros/navigate.yaml by default); the
     arguments here override the ones a run always sets. ROS_PACKAGE_PATH must include
     src/lwmnav/ros, where roslaunch finds the package "lwmnav" and its nodes. -->
<launch>
  <arg name="model" doc="an ONNX file from `lwmnav export onnx`"/>
  <arg name="goal_image" default="" doc="the goal image file (empty: wait for one on the goal topic)"/>
  <arg name="params" default="$(dirname)/../../../../configs/ros/navigate.yaml" doc="the nodes' parameters"/>
  <arg name="output" default="screen" doc="where the nodes' log lines go: screen or log"/>

  <rosparam command="load" file="$(arg params)"/>

  <node name="navigate" pkg="lwmnav" type="lwmnav_navigate" output="$(arg output)" required="false">
    <param name="model" value="$(arg model)"/>
    <param name="goal_image" value="$(arg goal_image)"/>
  </node>

  <node name="controller" pkg="lwmnav" type="lwmnav_controller" output="$(arg output)" respawn="true"/>
</launch>
