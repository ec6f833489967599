"""prefevo: evolutionary robotics steered by a fitness function and a user's preferences."""

__version__ = "0.1.0"
