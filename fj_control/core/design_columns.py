"""Column offsets of the design buffer of ``joint_controller._Derived`` (DESIGN_FIELDS order:
phi 25, gamma 5, obs_gain 5, k 5, then one column each); checked by the tests.

A module of its own so that the numpy side (:mod:`.kernels`) and the compiled tick
(:mod:`._numba_kernels`) both read them without importing each other.
"""
PHI, GAMMA, OBS_GAIN, K = 0, 25, 30, 35
R, STIFFNESS, INERTIA, DAMPING, MOTOR_INERTIA, MOTOR_DAMPING, SPRING_DAMPING = range(40, 47)
FEEDFORWARD, DISTURBANCE, SLOPE, MODIFICATION, ROBUST_GAIN, LIMIT = range(47, 53)
DESIGN_WIDTH = 53
