"""The package version, read by pyproject.toml (setuptools dynamic) and by the hub, without the package's lazy attributes."""

__version__ = "0.1.0"
