<!-- For users with ROS 2: `ros2 launch launch-scripts/freeplay.launch.xml config:=/path/to/freeplay.toml`.
     freeplay is a plain executable (no ROS build needed); build it with `cargo build --release`. -->
<launch>
  <arg name="config" default="$(dirname)/freeplay.toml"/>
  <arg name="binary" default="$(dirname)/../target/release/freeplay"/>
  <executable cmd="$(var binary) run --config $(var config) --no-record" output="screen" name="freeplay"/>
</launch>
