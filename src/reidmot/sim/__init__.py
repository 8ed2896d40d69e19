"""Simulated robot-view world: scenes, camera images, LiDAR scans, ground truth and 3D detections,
written in the KITTI tracking layout so the whole system runs without a dataset.

Main entry points: :func:`simulate` (one sequence), :func:`export_reid_crops` (Market-1501-style
crops of every identity) and :data:`SCENARIOS`. See ``docs/simulator.md``.
"""

from reidmot.sim.reid_export import export_reid_crops
from reidmot.sim.scenarios import DEFAULT_SCENARIO, SCENARIOS
from reidmot.sim.simulate import SceneRunner, SimConfig, SimResult, occlusion_level, simulate

__all__ = [
    "DEFAULT_SCENARIO",
    "SCENARIOS",
    "SceneRunner",
    "SimConfig",
    "SimResult",
    "export_reid_crops",
    "occlusion_level",
    "simulate",
]
