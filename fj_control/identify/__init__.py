"""fj-identify: the two-inertia parameters of a real joint from an excitation experiment.

Pure parts (no rclpy): :mod:`excitation` (multisine, chirp, PRBS), :mod:`experiment`
(the hold loop, the sequence of the run, limit pre-checks and aborts), :mod:`frf`
(closed-loop FRF with the excitation as instrument), :mod:`fit` (weighted least squares
of the two-inertia model, Coulomb friction), :mod:`pose` (J_L(q) against M_ii(q)),
:mod:`output` (identified.yaml, identification.csv, Bode figure). The ROS runner is
:mod:`runner`, the console script :mod:`cli`.
"""
