"""Shipped rig configurations (TOML), read with ``importlib.resources``."""
