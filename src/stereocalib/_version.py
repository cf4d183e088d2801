"""The package version (layer 0: importable from every layer without importing the package root)."""

__version__ = "0.1.0"
