"""Score an estimated trajectory file against a reference file, as ``evo_ape``/``evo_rpe`` do.

``hybridnav eval`` must give the numbers a user gets from evo on the same files,
so this module calls evo's own readers (``file_interface``), pairing
(``PoseTrajectory3D.sync_with``, nearest time within 10 ms: evo's defaults) and
metric functions (``main_ape.ape``, ``main_rpe.rpe``) with evo's command-line
defaults, not a re-implementation.  On this branch the one trajectory-metrics
module of issue 20 does not exist yet, so evo is called directly here.

Formats (SPEC-free, the field's own): TUM (``t x y z qx qy qz qw``), KITTI (12
numbers per line, the row-major 3×4 ``[R|t]``, no stamps: poses pair by index as
evo does) and EuRoC ground truth (CSV ``#timestamp [ns], p x y z, q w x y z, ...``;
evo's ``euroc`` mode, where the estimate is TUM).  Detection looks at the first
data line: commas mean EuRoC, 12 numbers KITTI, 8 numbers TUM.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.errors import ConfigError, InputError


class TrajectoryFormat(StrEnum):
    """The trajectory file formats ``eval`` reads (evo's sub-command names)."""

    tum = "tum"
    kitti = "kitti"
    euroc = "euroc"


class DeltaUnit(StrEnum):
    """RPE segment units, evo's letters: ``f`` frames, ``m`` metres."""

    f = "f"
    m = "m"


MAX_TIME_DIFF_S = 0.01
"""Largest stamp difference of a pose pair (evo's ``--t_max_diff`` default)."""


@dataclass(frozen=True)
class EvalSettings:
    """How to score: evo's options that ``hybridnav eval`` exposes."""

    align: bool = False
    """SE(3) Umeyama alignment of the estimate onto the reference (evo's ``--align``)."""
    delta: float = 1.0
    """RPE segment length (evo's ``--delta``)."""
    delta_unit: DeltaUnit = DeltaUnit.f


@dataclass(frozen=True)
class EvalResult:
    """The figures of one evaluation and the paired, aligned poses for the plots."""

    formats: tuple[TrajectoryFormat, TrajectoryFormat]
    pairing: str
    """``"index"`` (KITTI) or ``"time"`` (nearest stamp within ``MAX_TIME_DIFF_S``)."""
    pairs: int
    ate_m: dict[str, float]
    ate_rot_deg: dict[str, float]
    rpe_m: dict[str, float]
    rpe_rot_deg: dict[str, float]
    ref_xyz: np.ndarray
    est_xyz: np.ndarray
    """Estimate positions after the alignment (when ``align``)."""
    ate_errors_m: np.ndarray
    ate_rot_errors_deg: np.ndarray
    rpe_errors_m: np.ndarray
    stamps_s: np.ndarray | None
    """Reference stamps of the pairs (``None`` for KITTI)."""
    alignment: np.ndarray | None
    """The 4×4 applied to the estimate (``align``), else ``None``."""

    def document(self, ref: Path, est: Path, settings: EvalSettings) -> dict[str, Any]:
        """``eval.json``: inputs, settings and every statistic."""
        return {
            "reference": str(ref),
            "estimate": str(est),
            "formats": {"reference": self.formats[0].value, "estimate": self.formats[1].value},
            "pairing": self.pairing,
            "pairs": self.pairs,
            "align": settings.align,
            "alignment": None if self.alignment is None else self.alignment.tolist(),
            "ate_m": self.ate_m,
            "ate_rot_deg": self.ate_rot_deg,
            "rpe": {"delta": settings.delta, "delta_unit": settings.delta_unit.value},
            "rpe_m": self.rpe_m,
            "rpe_rot_deg": self.rpe_rot_deg,
        }


def detect_format(path: Path) -> TrajectoryFormat:
    """The format of ``path`` from its first data line (see the module docstring).

    Raises:
        InputError: the file is missing, empty, or its first line fits no format.
    """
    if not path.is_file():
        raise InputError(path, "file not found")
    with path.open(encoding="utf-8", errors="replace") as fh:
        for number, line in enumerate(fh, 1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            if "," in text:
                return TrajectoryFormat.euroc
            n = len(text.split())
            if n == 12:
                return TrajectoryFormat.kitti
            if n == 8:
                return TrajectoryFormat.tum
            raise InputError(
                path,
                f"{n} columns: not TUM (8), KITTI (12) or EuRoC (CSV); give --format",
                f"line {number}",
            )
    raise InputError(path, "no trajectory data (empty file)")


def read_trajectory(path: Path, fmt: TrajectoryFormat) -> Any:
    """The file as evo reads it (``PoseTrajectory3D``; ``PosePath3D`` for KITTI).

    Raises:
        InputError: evo cannot read the file as ``fmt``; the message is evo's.
    """
    from evo.tools import file_interface

    readers = {
        TrajectoryFormat.tum: file_interface.read_tum_trajectory_file,
        TrajectoryFormat.kitti: file_interface.read_kitti_poses_file,
        TrajectoryFormat.euroc: file_interface.read_euroc_csv_trajectory,
    }
    if not path.is_file():
        raise InputError(path, "file not found")
    logging.getLogger("evo").setLevel(logging.ERROR)
    try:
        traj = readers[fmt](str(path))
    except (file_interface.FileInterfaceException, ValueError, IndexError) as exc:
        raise InputError(path, f"not a {fmt.value} trajectory: {exc}") from exc
    if traj.num_poses < 2:
        raise InputError(path, f"{traj.num_poses} pose(s); at least 2 are needed")
    return traj


def _stats(result: Any) -> dict[str, float]:
    return {k: float(v) for k, v in result.stats.items()}


def evaluate_files(
    ref_path: Path,
    est_path: Path,
    settings: EvalSettings,
    fmt: TrajectoryFormat | None = None,
) -> EvalResult:
    """Pair, (align and) score ``est_path`` against ``ref_path`` with evo's functions.

    Raises:
        InputError: unreadable files, a KITTI file beside a stamped one, different
            pose counts under index pairing, or no pose pairs within 10 ms.
    """
    from evo.core import metrics
    from evo.core.sync import SyncMethod
    from evo.core.trajectory import PoseTrajectory3D
    from evo.main_ape import ape
    from evo.main_rpe import rpe

    formats = (fmt or detect_format(ref_path), fmt or detect_format(est_path))
    ref = read_trajectory(ref_path, formats[0])
    est = read_trajectory(est_path, formats[1])
    stamped = [isinstance(t, PoseTrajectory3D) for t in (ref, est)]
    if all(stamped):
        try:
            ref, est = ref.sync_with(
                est, sync_method=SyncMethod.nearest_time, max_diff=MAX_TIME_DIFF_S
            )
        except Exception as exc:  # evo raises its SyncException or a bare ValueError
            raise InputError(est_path, f"no pose pairs with {ref_path.name}: {exc}") from exc
        pairing = "time"
    elif any(stamped):
        raise ConfigError(
            est_path, f"cannot pair a {formats[1].value} file with a {formats[0].value} file"
        )
    else:
        if ref.num_poses != est.num_poses:
            raise InputError(
                est_path,
                f"{est.num_poses} poses, the reference {ref_path.name} has {ref.num_poses}; "
                "KITTI files pair by index",
            )
        pairing = "index"
    if ref.num_poses < 2:
        raise InputError(est_path, f"only {ref.num_poses} pose pair(s) with {ref_path.name}")
    unit = metrics.Unit.frames if settings.delta_unit is DeltaUnit.f else metrics.Unit.meters

    def run_ape(relation: Any) -> Any:
        return ape(copy.deepcopy(ref), copy.deepcopy(est), relation, align=settings.align)

    def run_rpe(relation: Any) -> Any:
        try:
            return rpe(
                copy.deepcopy(ref), copy.deepcopy(est), relation,
                delta=settings.delta, delta_unit=unit, align=settings.align,
            )  # fmt: skip
        except metrics.MetricsException as exc:
            raise InputError(est_path, f"RPE: {exc}") from exc

    ate = run_ape(metrics.PoseRelation.translation_part)
    ate_rot = run_ape(metrics.PoseRelation.rotation_angle_deg)
    rpe_t = run_rpe(metrics.PoseRelation.translation_part)
    rpe_r = run_rpe(metrics.PoseRelation.rotation_angle_deg)
    aligned = ate.trajectories.get("estimate", est)
    alignment = None
    if settings.align and "alignment_transformation_sim3" in ate.np_arrays:
        alignment = np.asarray(ate.np_arrays["alignment_transformation_sim3"], dtype=float)
    return EvalResult(
        formats=formats,
        pairing=pairing,
        pairs=int(ref.num_poses),
        ate_m=_stats(ate),
        ate_rot_deg=_stats(ate_rot),
        rpe_m=_stats(rpe_t),
        rpe_rot_deg=_stats(rpe_r),
        ref_xyz=np.asarray(ref.positions_xyz),
        est_xyz=np.asarray(aligned.positions_xyz),
        ate_errors_m=np.asarray(ate.np_arrays["error_array"]),
        ate_rot_errors_deg=np.asarray(ate_rot.np_arrays["error_array"]),
        rpe_errors_m=np.asarray(rpe_t.np_arrays["error_array"]),
        stamps_s=np.asarray(ref.timestamps) - ref.timestamps[0] if pairing == "time" else None,
        alignment=alignment,
    )
