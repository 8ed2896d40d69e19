"""Command-line front ends for tracking and evaluation (``track``, ``eval``, ``run``, ``demo``)."""
