"""The map stage: laser scans accumulated along the fused trajectory into a coloured cloud."""

from __future__ import annotations

from hybridnav.stages.contract import Stage
from hybridnav.stages.map.config import MapConfig
from hybridnav.stages.map.stage import run

STAGE = Stage(
    name="map",
    kinds=("navigation",),
    needs=("fuse",),
    outputs=("map.ply", "map_metrics.json"),
    run=run,
    config_model=MapConfig,
)

__all__ = ["STAGE", "MapConfig"]
