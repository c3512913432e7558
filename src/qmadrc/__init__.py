"""qmadrc: quadrotor-manipulator simulation and Active Disturbance Rejection Control."""

__version__ = "0.1.0"
