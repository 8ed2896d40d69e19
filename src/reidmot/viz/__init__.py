"""Plots, image and bird's-eye-view rendering."""
