"""IMU-rate trajectories: the dense fused one and the IMU-only baseline.

* dense: from every optimised keyframe state (pose, velocity, bias), the IMU
  is propagated to the next keyframe; the map stage de-skews scans with it.
* IMU-only: the same IMU integrated alone from the same initial state and
  initial bias estimate — the strapdown INS without any correction.  It is
  integrated keyframe interval by keyframe interval, each interval starting
  from where the previous prediction ended, which is mathematically one long
  preintegration (``tests/stages/fuse/test_imu_only.py`` checks that against a
  single GTSAM ``NavState`` prediction) but keeps the preintegrated
  quantities small.

Both come out in chunks, written to their files as they are made, so that a
long session's IMU-rate trajectories never have to be in memory at once.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator

import gtsam
import numpy as np
from hybridnav.stages.fuse.imu import ImuTimeline
from hybridnav.stages.fuse.initialise import InitialState

IMU_ONLY_CHUNK_S = 1.0


def _matrices(states: list[gtsam.NavState]) -> np.ndarray:
    return np.stack([s.pose().matrix() for s in states]) if states else np.zeros((0, 4, 4))


Chunk = tuple[np.ndarray, np.ndarray]
"""(t_ns (n,), T_W_B (n, 4, 4)) of consecutive samples."""


def dense_chunks(
    timeline: ImuTimeline,
    params: gtsam.PreintegrationCombinedParams,
    keyframe_t_ns: np.ndarray,
    states: list,
    decimation: int,
) -> Iterator[Chunk]:
    """``T_W_B`` at IMU sample times between keyframes, keyframe interval by interval.

    Every chunk ends on a keyframe, where the optimised pose replaces the propagated one.
    """
    yield np.asarray([keyframe_t_ns[0]], dtype=np.int64), states[0][0].matrix()[None]
    for k in range(len(states) - 1):
        pose, vel, bias = states[k]
        nav = gtsam.NavState(pose.rotation(), pose.translation(), vel)
        t, s = timeline.propagate(
            nav, bias, params, int(keyframe_t_ns[k]), int(keyframe_t_ns[k + 1]), decimation
        )
        yield t, np.concatenate([_matrices(s[:-1]), states[k + 1][0].matrix()[None]])


def imu_only_chunks(
    timeline: ImuTimeline,
    params: gtsam.PreintegrationCombinedParams,
    init: InitialState,
    boundaries_ns: np.ndarray,
    decimation: int,
) -> Iterator[Chunk]:
    """Dead reckoning from the initial state (the uncorrected INS), one chunk per interval
    of ``boundaries_ns`` (the keyframe times: every chunk ends on one), each starting
    where the previous one's prediction ended."""
    nav = gtsam.NavState(init.pose.rotation(), init.pose.translation(), init.velocity)
    yield np.asarray([init.t_ns], dtype=np.int64), init.pose.matrix()[None]
    for t, t_next in itertools.pairwise(boundaries_ns):
        ts, states = timeline.propagate(nav, init.bias, params, int(t), int(t_next), decimation)
        yield ts, _matrices(states)
        nav = states[-1]


def collect(chunks: Iterable[Chunk]) -> Chunk:
    """All chunks as two arrays (for short sessions and tests)."""
    parts = list(chunks)
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def imu_only_trajectory(
    timeline: ImuTimeline,
    params: gtsam.PreintegrationCombinedParams,
    init: InitialState,
    t_end_ns: int,
    decimation: int,
) -> Chunk:
    """The whole dead-reckoned trajectory as arrays, integrated in one-second chunks."""
    step = round(IMU_ONLY_CHUNK_S * 1e9)
    bounds = np.append(np.arange(init.t_ns, t_end_ns, step, dtype=np.int64), t_end_ns)
    return collect(imu_only_chunks(timeline, params, init, bounds, decimation))
