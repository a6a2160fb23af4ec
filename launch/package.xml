<?xml version="1.0"?>
<!-- Makes this folder the ROS package "tagloc" for roslaunch: put it on ROS_PACKAGE_PATH. -->
<package format="2">
  <name>tagloc</name>
  <version>0.1.0</version>
  <description>tagloc's ROS 1 nodes (tagloc ros NODE) and launch files</description>
  <maintainer email="tagloc@example.invalid">tagloc</maintainer>
  <license>BSD</license>
</package>
