# The rosdep keys package.xml uses, as ros/rosdistro defines them (a vendored excerpt;
# rosdep resolves a key from these and nothing else). test/test_rosdep.py checks that
# every <*depend> of package.xml is here and that every pip-only dependency is in the
# install section (docs/ROS2.md).
#
# ros_packages: packages of rosdistro's jazzy/distribution.yaml (rosdep resolves them
# to ros-jazzy-<name>, with dashes).
ros_packages:
  ament_copyright: ament_lint
  ament_flake8: ament_lint
  ament_pep257: ament_lint
  ament_index_python: ament_index
  builtin_interfaces: rcl_interfaces
  diagnostic_msgs: common_interfaces
  geometry_msgs: common_interfaces
  launch: launch
  launch_ros: launch_ros
  nav_msgs: common_interfaces
  rcl_interfaces: rcl_interfaces
  rclpy: rclpy
  rosgraph_msgs: rcl_interfaces
  ros2launch: launch_ros
  sensor_msgs: common_interfaces
  std_msgs: common_interfaces
  std_srvs: common_interfaces
  tf2_msgs: geometry2
  visualization_msgs: common_interfaces
# rules: keys of rosdep/base.yaml or rosdep/python.yaml (the file named beside each key;
# the Ubuntu entry shown)
rules:
  python3-flake8:      # rosdep/python.yaml
    ubuntu: [python3-flake8]
  python3-matplotlib:  # rosdep/python.yaml
    ubuntu: [python3-matplotlib]
  python3-numpy:       # rosdep/python.yaml
    ubuntu: [python3-numpy]
  python3-pytest:      # rosdep/python.yaml
    ubuntu: [python3-pytest]
  python3-rosbags-pip:  # rosdep/python.yaml
    ubuntu:
      pip:
        packages: [rosbags]
  python3-scipy:       # rosdep/python.yaml
    ubuntu: [python3-scipy]
  python3-yaml:        # rosdep/python.yaml
    ubuntu: [python3-yaml]
# no rule in rosdistro (python3-osqp-pip and python3-mcap-pip do not exist): not in
# package.xml as keys; installed with pip, as the install section (docs/ROS2.md) says
pip_only: [osqp, mcap, mujoco]
