"""khc: compile knowledge bases about a robot and its world into hierarchies of POMDPs."""

__version__ = "0.1.0"
