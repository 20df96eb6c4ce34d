# control_msgs/msg/JointTolerance, field for field as published by ros-controls/control_msgs
# (jazzy branch). How far a joint may stray from its set point: 0 = the server's default,
# -1 = no limit (a default is removed).

string name
float64 position      # rad (revolute) or m (prismatic)
float64 velocity      # rad/s or m/s
float64 acceleration  # rad/s^2 or m/s^2
