"""End-to-end runs over datasets: detections (+ appearance) → tracker → result files → metrics.

This layer joins ``data``, ``tracking``, ``reid``/``detection`` (optional) and ``eval``; the command line
and the study grids call it.
"""

from reidmot.online.run import RunSettings, evaluate_run, track_run, track_sequence

__all__ = ["RunSettings", "evaluate_run", "track_run", "track_sequence"]
