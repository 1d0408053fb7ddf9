"""One quadrotor's brain: its optimal control problem and its process loop."""
