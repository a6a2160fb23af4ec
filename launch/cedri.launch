<!-- The CeDRI system on simulated time: map_server, the simulator, amcl (with the ceiling markers when
     markers:=true) and the robot_cedri router, which drives the route once amcl's pose is there and asks for a
     marker correction at its start and at each waypoint. route is a route name or START:GOAL node ids.
     Run with launch/ on ROS_PACKAGE_PATH:
       ROS_PACKAGE_PATH=$PWD/launch roslaunch launch/cedri.launch map:=$PWD/cedri_map/cedri.yaml route:=1 -->
<launch>
  <arg name="map"/>
  <arg name="route" default="1"/>
  <arg name="markers" default="true"/>
  <arg name="real_time_factor" default="1.0"/>
  <arg name="seed" default="1"/>
  <arg name="initial_pose_x" default="0.0"/>
  <arg name="initial_pose_y" default="0.0"/>
  <arg name="initial_pose_a" default="0.0"/>

  <param name="/use_sim_time" value="true"/>

  <node pkg="tagloc" type="tagloc_ros" name="map_server" args="map_server $(arg map)"/>

  <node pkg="tagloc" type="tagloc_ros" name="sim" args="sim">
    <param name="route" value="$(arg route)" type="str"/>
    <param name="drive" value="cmd_vel"/>
    <param name="camera" value="$(arg markers)"/>
    <param name="real_time_factor" value="$(arg real_time_factor)"/>
    <param name="seed" value="$(arg seed)"/>
  </node>

  <node pkg="tagloc" type="tagloc_ros" name="amcl" args="amcl">
    <param name="config" value="cedri_tracking"/>
    <param name="initial_pose_x" value="$(arg initial_pose_x)"/>
    <param name="initial_pose_y" value="$(arg initial_pose_y)"/>
    <param name="initial_pose_a" value="$(arg initial_pose_a)"/>
    <param name="initial_cov_xx" value="0.0025"/>
    <param name="initial_cov_yy" value="0.0025"/>
    <param name="initial_cov_aa" value="0.0027"/>
    <param name="marker_db" value="cedri" if="$(arg markers)"/>
    <param name="trigger" value="request"/>
    <remap from="image" to="camera/image_raw"/>
    <remap from="camera_info" to="camera/camera_info"/>
  </node>

  <node pkg="tagloc" type="tagloc_ros" name="robot_cedri" args="route">
    <param name="route" value="$(arg route)" type="str"/>
    <param name="request_at_waypoints" value="$(arg markers)"/>
    <remap from="navigation_request" to="amcl/navigation_request"/>
  </node>
</launch>
