"""The package version, at the bottom of every layer."""

__version__ = "0.1.0"
