"""MLNav: learning-enhanced, safety-guaranteed path planning for Mars rovers."""

__version__ = "0.1.0"
