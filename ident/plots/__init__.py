"""Plots of model and identification results: each function returns a ``matplotlib.figure.Figure``."""
