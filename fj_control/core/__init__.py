"""The pure control core: numpy/scipy/cvxpy only, never rclpy or message types."""
