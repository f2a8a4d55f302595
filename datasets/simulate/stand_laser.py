"""The 2D laser of a calibration session: clean ranges by ray casting, then range noise.

Each beam is a fan of sub-rays across its footprint (``raycast.beam_bundle``);
every sub-ray's returned energy is weighted by the surface's reflectance, the
cosine of the incidence angle and a 1/r² fall-off beyond 10 m
(``SceneModel.laser_gain``).  A beam reports the energy-weighted mean distance
of its sub-rays, so a footprint straddling a depth discontinuity (the stand's
edges) gives a *mixed return* between foreground and background, and a beam
whose energy is too low (a black or far surface, a grazing angle, open space)
gives no return (NaN).  Ranges outside ``[range_min, range_max]`` are NaN too.

Other lasers (``laser_model.LaserModel``): a footprint of another width, echoes
(first, last, strongest, or mixed returns only some of the time, ``echoes.py``),
beam angles jittered in every scan, a range bias that depends on the surface's
reflectance and the incidence angle, and range noise that grows with range.
"""

from __future__ import annotations

import numpy as np
from hybridnav.datasets.sensors import LaserConfig
from hybridnav.datasets.simulate.echoes import reported_ranges
from hybridnav.datasets.simulate.laser_model import LaserModel
from hybridnav.datasets.simulate.raycast import beam_bundle, mixed_returns
from hybridnav.datasets.simulate.stand_scene import SceneModel

MIN_ENERGY = 0.02
"""Returned-energy threshold (units of a white surface at normal incidence within 10 m):
a 2 %-reflectance surface is seen only head-on and near, a grey one down to ~85° incidence."""


def clean_ranges(
    model: SceneModel,
    laser: LaserConfig,
    T_W_L: np.ndarray,
    divergence_rad: float,
    n_sub: int,
    min_energy: float = MIN_ENERGY,
) -> np.ndarray:
    """Noise-free ranges (num_beams,) of one scan from pose ``T_W_L``; NaN = no return.

    Args:
        divergence_rad: beam footprint width in the scan plane.
        n_sub: sub-rays per beam (1: an ideal thin beam, no mixed returns).
    """
    dirs_L, weights = beam_bundle(laser.angles, divergence_rad, n_sub)
    dirs_W = dirs_L @ T_W_L[:3, :3].T
    origin = T_W_L[:3, 3][None, :]
    hits = model.cast(origin, dirs_W)
    gain = model.laser_gain(hits, origin, dirs_W)
    shape = (laser.num_beams, n_sub)
    r = mixed_returns(hits.t_hit.reshape(shape), weights, min_energy, gain.reshape(shape))
    r[~((r >= laser.range_min) & (r <= laser.range_max))] = np.nan
    return r


def model_ranges(
    model: SceneModel,
    laser: LaserConfig,
    T_W_L: np.ndarray,
    n_sub: int,
    laser_model: LaserModel,
    rng: np.random.Generator,
    min_energy: float = MIN_ENERGY,
) -> np.ndarray:
    """Noise-free ranges of one scan by ``laser_model`` (one draw of its jitter and echoes).

    The beams are cast at their jittered angles; the scan reports them at the nominal ones.
    """
    angles = laser.angles
    if laser_model.angle_jitter > 0.0:
        jitter = rng.uniform(-laser_model.angle_jitter, laser_model.angle_jitter, len(angles))
        angles = angles + jitter * laser.angle_increment
    divergence = laser_model.divergence_increments * abs(laser.angle_increment)
    dirs_L, weights = beam_bundle(angles, divergence, n_sub)
    dirs_W = dirs_L @ T_W_L[:3, :3].T
    origin = T_W_L[:3, 3][None, :]
    hits = model.cast(origin, dirs_W)
    terms = model.laser_terms(hits, origin, dirs_W)
    t_hit = hits.t_hit + laser_model.reflectance_bias_m * (1.0 - terms.reflectance)
    t_hit += laser_model.incidence_bias_m * (1.0 - terms.cos_incidence)
    shape = (laser.num_beams, n_sub)
    r = reported_ranges(
        t_hit.reshape(shape),
        weights,
        terms.gain.reshape(shape),
        min_energy,
        laser_model.edge_response,
        laser_model.echo_separation_m,
        laser_model.mixed_probability,
        rng,
    )
    r[~((r >= laser.range_min) & (r <= laser.range_max))] = np.nan
    return r


def noisy_ranges(
    clean: np.ndarray,
    laser: LaserConfig,
    sigma: float,
    rng: np.random.Generator,
    sigma_per_m: float = 0.0,
) -> np.ndarray:
    """One measured scan (float32): Gaussian range noise on every return, limits re-applied.

    The noise's σ is ``sigma + sigma_per_m · range`` (``LaserModel.range_noise_per_m``).
    """
    if sigma_per_m > 0.0:
        scale = sigma + sigma_per_m * np.nan_to_num(clean)
        r = clean + rng.normal(0.0, 1.0, clean.shape) * scale
    else:
        r = clean + rng.normal(0.0, sigma, clean.shape) if sigma > 0.0 else clean.copy()
    r[~((r >= laser.range_min) & (r <= laser.range_max))] = np.nan
    return r.astype(np.float32)


def beams_per_surface(model: SceneModel, laser: LaserConfig, T_W_L: np.ndarray) -> np.ndarray:
    """How many beam centres of a scan from ``T_W_L`` hit each surface of ``model``."""
    dirs_L, _ = beam_bundle(laser.angles, 0.0, 1)
    hits = model.cast(T_W_L[:3, 3][None, :], dirs_L @ T_W_L[:3, :3].T)
    return np.bincount(hits.geometry_ids[hits.hit], minlength=len(model.surfaces))
