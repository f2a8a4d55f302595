"""What a laser beam reports when its footprint falls on several surfaces: echoes.

The sub-rays of a beam (``raycast.beam_bundle``) are grouped into *echoes*:
sorted by distance, a gap wider than the pulse separation starts a new echo;
each echo has the summed energy of its sub-rays and their energy-weighted
mean distance.  A scanner then reports one of them (first, last, strongest)
or, for phase-measuring scanners, the energy-weighted mean of all sub-rays
(``raycast.mixed_returns``: a *mixed return* between the surfaces).
"""

from __future__ import annotations

import numpy as np
from hybridnav.datasets.simulate.raycast import mixed_returns


def echoes(
    t_hit: np.ndarray, energy: np.ndarray, separation: float
) -> tuple[np.ndarray, np.ndarray]:
    """Echoes of every beam, nearest first: (ranges, energies), both (n_beams, n_sub).

    Args:
        t_hit: (n_beams, n_sub) sub-ray distances (inf on a miss).
        energy: (n_beams, n_sub) returned energy of each sub-ray (profile weight · gain).
        separation: distance gap that separates two echoes (m).

    Unused echo slots have energy 0 and range NaN.
    """
    n_beams, n_sub = t_hit.shape
    order = np.argsort(t_hit, axis=1, kind="stable")
    t = np.take_along_axis(t_hit, order, axis=1)
    e = np.where(np.isfinite(t), np.take_along_axis(energy, order, axis=1), 0.0)
    with np.errstate(invalid="ignore"):  # inf − inf between two misses: no gap
        gaps = np.diff(t, axis=1) > separation
    group = np.concatenate([np.zeros((n_beams, 1), int), np.cumsum(gaps, axis=1)], axis=1)
    t0 = np.where(np.isfinite(t), t, 0.0)
    e_out = np.zeros((n_beams, n_sub))
    r_out = np.full((n_beams, n_sub), np.nan)
    for g in range(n_sub):
        m = group == g
        eg = (e * m).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            rg = (e * t0 * m).sum(axis=1) / eg
        e_out[:, g] = eg
        r_out[:, g] = np.where(eg > 0.0, rg, np.nan)
    return r_out, e_out


def reported_ranges(
    t_hit: np.ndarray,
    weights: np.ndarray,
    gain: np.ndarray,
    min_energy: float,
    response: str,
    separation: float,
    mixed_probability: float = 0.5,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The range each beam reports, (n_beams, n_sub) -> (n_beams,); NaN = no return.

    ``response``: ``mean`` (``raycast.mixed_returns``), ``first``/``last`` (the nearest/
    farthest echo of at least ``min_energy``), ``strongest``, or ``mixed`` (the mean with
    probability ``mixed_probability`` per beam, else the strongest; needs ``rng``).
    """
    mean = mixed_returns(t_hit, weights, min_energy, gain)
    if response == "mean":
        return mean
    energy = np.where(np.isfinite(t_hit), gain, 0.0) * weights[None, :]
    r, e = echoes(t_hit, energy, separation)
    strong = e >= min_energy
    rows = np.arange(len(r))
    if response == "first":
        k = np.argmax(strong, axis=1)
    elif response == "last":
        k = r.shape[1] - 1 - np.argmax(strong[:, ::-1], axis=1)
    else:
        k = np.argmax(e, axis=1)
    out = np.where(strong[rows, k], r[rows, k], np.nan)
    if response == "mixed":
        assert rng is not None, "edge_response 'mixed' draws per beam"
        take_mean = rng.random(len(out)) < mixed_probability
        out = np.where(take_mean, mean, out)
    elif response not in ("first", "last", "strongest"):
        raise ValueError(f"unknown edge response {response!r}")
    return out
