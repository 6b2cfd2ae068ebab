"""Plots and the 3-D view."""
