"""HOUND sim-to-real toolkit: the core contracts (robot, gait clock, observation, policy bundle)
and the robot runtime. See docs/ARCHITECTURE.md for the map."""

__version__ = "0.1.0"
