"""shoerig: camera-based identification of third-rail shoegear, and the speed it allows."""

__version__ = "0.1.0"
