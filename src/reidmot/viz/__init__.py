"""Plots, image and bird's-eye-view rendering: annotated tracking videos and BEV LiDAR plots."""

from reidmot.viz.bev import plot_bev_lidar
from reidmot.viz.video import BevView, draw_bev, draw_camera, id_colour, render_tracking_video


def rerun_logger(path, app_id: str = "reidmot"):
    """A :class:`reidmot.viz.rerun_log.RerunLogger` writing ``path``; a missing rerun-sdk is a one-line error."""
    try:
        from reidmot.viz.rerun_log import RerunLogger
    except ModuleNotFoundError as err:
        if (err.name or "").split(".")[0] != "rerun":
            raise
        raise ValueError("--rerun needs rerun-sdk, which is not installed: pip install 'reidmot[viz]'") from err
    return RerunLogger(path, app_id=app_id)


__all__ = ["BevView", "draw_bev", "draw_camera", "id_colour", "plot_bev_lidar", "render_tracking_video", "rerun_logger"]
