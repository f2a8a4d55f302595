"""Configuration of the report stage (section ``report:`` of a run config)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class ReportConfig(BaseModel):
    """What the report and the rerun recording contain."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    rpe_segments_m: tuple[float, ...] = (1.0, 10.0, 100.0)
    """Segment lengths of the relative pose error (SPEC section 7)."""
    figure_dpi: int = Field(110, gt=20)
    """Resolution of the PNG figures."""
    figure_workers: int = Field(2, ge=1)
    """Figures drawn at once, each in a forked child process (1: in place).  Parallel
    drawing shortens the stage's wall time on an idle machine and costs CPU time for the
    forks (docs/throughput.md, docs/decisions/25-report-figures-and-images.md)."""
    overlays: int = Field(6, ge=0)
    """Calibration overlays (laser points on images) shown in the report."""
    rerun: bool = True
    """Write ``recording.rrd``."""
    rerun_image_hz: float = Field(2.0, gt=0.0)
    """Camera images per second of data in the recording, which bounds its size: the first
    frame at or after each ``1/rate`` period, logged as its stored bytes when it is an 8-bit
    PNG or a JPEG file (no decoding), otherwise JPEG-encoded (docs/decisions/25-*.md)."""
    rerun_jpeg_quality: int = Field(80, ge=10, le=100)
    """JPEG quality of the images that are re-encoded (bag messages, 16-bit PNGs)."""
    rerun_scan_hz: float = Field(10.0, gt=0.0)
    """Laser scans per second of data in the recording."""
    rerun_map_points: int = Field(300_000, gt=0)
    """Largest number of map points in the recording (evenly subsampled beyond)."""
    rerun_pose_hz: float = Field(50.0, gt=0.0)
    """Body poses per second of data in the recording."""
