"""The paper's experiments, offline (no ROS in the loop).

``grid``: the sec. 4.1 joint step over the grid of poses and model errors; ``path``: the
sec. 4.2 six-axis path (a package, one module per concern); ``tuning``: the sweep of the
robust method's lambda and D over the grid; ``figures``: the sec. 4.1 figures; ``cli``: the
``fj-experiment`` command. The ROS and CAN runs of the same experiments are in
:mod:`fj_control.bringup`.
"""
