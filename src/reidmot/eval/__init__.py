"""Evaluation: TrackEval wrapper, ReID metrics, tables."""
