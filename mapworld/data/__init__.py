"""Data: the embedded world, sensor profiles, the sample contract and the shared data module."""
