"""mapworld: a PyTorch Lightning model zoo for end-to-end driving planners."""

__version__ = "0.1.0"
