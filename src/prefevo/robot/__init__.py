"""The simulated quadruped: its MJCF model, sensors, controller and batched evaluation."""
