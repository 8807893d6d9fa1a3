"""Plots of identification results (matplotlib, Agg backend); each function writes one figure file."""
