"""Experiment grids that reproduce and extend the paper's tables and figures."""
