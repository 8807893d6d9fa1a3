"""Simulated devices: peers of the real ones behind the same interfaces, driven by the isolator model."""
