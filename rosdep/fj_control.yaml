# rosdep rules for the one dependency of fj_control that rosdistro's rosdep/python.yaml has
# no key for (checked against ros/rosdistro master, 2026-08): the ruckig Python wheel.
# (rosdistro's `ruckig` key is the C++ library package ros-jazzy-ruckig, without the Python
# module.) Add it on a robot PC before `rosdep install`:
#   echo "yaml file://$PWD/rosdep/fj_control.yaml" | \
#     sudo tee /etc/ros/rosdep/sources.list.d/50-fj-control.list && rosdep update
python3-ruckig-pip:
  debian:
    pip:
      packages: [ruckig]
  ubuntu:
    pip:
      packages: [ruckig]
