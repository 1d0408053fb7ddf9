"""The physical world: the simulator with its noise, and the logger that scores the mission."""
