<!-- For users with ROS 2: `ros2 launch launch-scripts/freeplay.launch.xml config:=/path/to/freeplay.toml`.
     freeplay is a plain executable (no ROS build needed): build it first with cargo (release profile).
     The node records to record_dir (MCAP, rosbag2-compatible: `ros2 bag play` reads it). -->
<launch>
  <arg name="config" default="$(dirname)/freeplay.toml"/>
  <arg name="binary" default="$(dirname)/../target/release/freeplay"/>
  <arg name="record_dir" default="$(dirname)/../recordings"/>
  <executable cmd="$(var binary) run --config $(var config) --record-dir $(var record_dir)" output="screen" name="freeplay"/>
</launch>
