"""Configuration of the map stage (section ``map:`` of a run config)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class MapConfig(BaseModel):
    """How laser points become the coloured 3D cloud ``map.ply``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    trajectory_file: str = "trajectory_fused_dense.tum"
    """TUM file (in ``OUT/<dataset>/``) along which the scans are placed: the fuse stage's
    IMU-rate trajectory by default; ``trajectory_gt.tum`` maps along the truth, which
    separates mapping errors from navigation errors."""
    lasers: tuple[str, ...] | None = None
    """Laser sensors to accumulate (``scan0``, ``scan1``); ``None`` takes every laser."""
    voxel_size_m: float = Field(0.1, gt=0.0)
    """Edge of the voxels the cloud is averaged over (open3d ``voxel_down_sample``); 10 cm
    keeps a street-scale map of a minute's drive near 10^6 points."""
    chunk_scans: int = Field(400, gt=0)
    """Scans accumulated before an intermediate voxel pass, which bounds memory by the
    map's size instead of the session's length."""
    outlier_neighbors: int = Field(20, gt=0)
    """Neighbours of open3d's statistical outlier filter."""
    outlier_std_ratio: float = Field(2.0, gt=0.0)
    """A point is an outlier when its mean neighbour distance exceeds the cloud's mean by
    this many standard deviations."""
    min_range_m: float = Field(0.0, ge=0.0)
    """Returns closer than this are dropped (the platform itself), on top of ``range_min``."""
    veil_min_angle_deg: float = Field(10.0, ge=0.0, lt=90.0)
    """Returns whose segment to a neighbouring beam's point lies within this angle of the
    beam are dropped as veiling points (mixed returns across a depth edge, and surfaces
    grazed below it): ROS ``laser_filters``' ``ScanShadowsFilter`` test and its usual
    10°.  0 keeps every return.  See docs/decisions/025-map-veiling-filter.md."""
    veil_neighbors: int = Field(1, ge=1)
    """Beams on each side the veiling test compares with."""
    color: bool = True
    """Colour points from the camera; without a camera every point stays uncoloured."""
    camera: str = "cam0"
    """Camera the colours come from."""
    color_max_dt_s: float = Field(3.0, gt=0.0)
    """A point is coloured from the frame nearest in time (to its observation) in which it is
    visible, searched within this window: a forward camera sees the ground and the walls
    beside the vehicle seconds before a vertical laser scans them."""
    color_frame_stride: int = Field(1, gt=0)
    """Use every n-th camera frame for colour (1 = all)."""
    color_max_depth_m: float = Field(25.0, gt=0.0)
    """Points farther from the camera than this stay uncoloured (too few pixels)."""
    occluder_window_s: float = Field(3.0, gt=0.0)
    """Map points observed within this time of a frame form the z-buffer of that frame (at
    least ``color_max_dt_s``)."""
    zbuffer_cell_px: int = Field(4, gt=0)
    """Pixel size of a z-buffer cell."""
    zbuffer_max_radius_cells: int = Field(8, gt=0)
    """Largest splat radius (cells) of a point in the z-buffer.  A point covers the gap to
    its neighbours, one voxel seen at its depth (``fx·voxel/z`` pixels, at least one cell),
    so that a background point seen through the gaps of a nearer surface counts as hidden."""
    depth_tolerance_rel: float = Field(0.15, ge=0.0)
    """A point is hidden when a splatted map point covers its pixel and its depth exceeds
    that point's depth times (1 + this) plus ``depth_tolerance_m``.  Loose, because splats
    also spread a surface seen at a grazing angle over its own farther parts (measured on
    the coloured-walls test scene: 0.05 calls 40 % of the truly visible points hidden,
    0.15 calls 2 % hidden and still catches 70 % of the truly hidden ones)."""
    depth_tolerance_m: float = Field(0.10, ge=0.0)
    """Absolute part of the visibility tolerance (noise, voxel size, grazing surfaces)."""
    uncolored_rgb: tuple[int, int, int] = (160, 160, 160)
    """RGB written for points no camera image coloured (the ``colored`` property is 0)."""
    tile_m: float = Field(25.6, gt=0.0)
    """Edge of the square tiles (x, y) the voxel hash is grouped in, the unit that goes to
    disk when the vehicle has left it and the unit of the tiled output (docs/throughput.md)."""
    tile_idle_s: float = Field(30.0, gt=0.0)
    """A tile no beam has reached for this many seconds of data is written to disk (read
    back if the vehicle returns): memory is the tiles of the last half minute, not the map."""
    slab_s: float = Field(5.0, gt=0.0)
    """Points are coloured and written in slabs of this many seconds of observation time;
    the slabs within the z-buffer window of the current frame are in memory."""
    tiled_output: bool = False
    """Also write the map as one PLY per tile under ``tiles/`` with ``tiles/index.json``
    (file, tile bounds, points), for maps too big to open as one file."""
