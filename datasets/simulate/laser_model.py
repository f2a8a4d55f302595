"""How the simulated 2D laser of a calibration session measures (light to import).

Real scanners differ in exactly the places a stand calibration reads its
edges from: how wide a beam's footprint is, what a beam reports when its
footprint straddles a depth edge, how well its beam angles are known, and
how its range depends on the surface.  ``LaserModel`` names these choices;
the default is the simulator's original laser (nine sub-rays over a 0.25°
footprint, energy-weighted mean range, exact angles, no bias), whose
sessions stay byte-identical.  Decision record: ``docs/decisions/22-laser-models.md``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

EdgeResponse = Literal["mean", "first", "last", "strongest", "mixed"]
EDGE_RESPONSES: tuple[str, ...] = ("mean", "first", "last", "strongest", "mixed")


class LaserModel(BaseModel):
    """The beam, echo and range model of the simulated laser."""

    model_config = ConfigDict(frozen=True, extra="forbid", use_attribute_docstrings=True)

    divergence_increments: float = Field(1.0, gt=0.0, le=8.0)
    """Footprint width in the scan plane, in angle increments (1 = the rig's 0.25°); the
    sub-rays (``beam_subrays``) are spread uniformly over it.  Wider footprints mix more
    beams at every edge."""
    edge_response: EdgeResponse = "mean"
    """What a beam whose footprint falls on several surfaces reports: ``mean`` the
    energy-weighted mean range (a mixed return, phase-measuring scanners), ``first`` /
    ``last`` the nearest / farthest echo with enough energy, ``strongest`` the echo of most
    energy (pulse scanners), ``mixed`` the mean with probability ``mixed_probability`` and the
    strongest echo otherwise, drawn per beam and scan."""
    mixed_probability: float = Field(0.5, ge=0.0, le=1.0)
    """With ``edge_response: mixed``, the chance that a straddling beam gives a mixed return."""
    echo_separation_m: float = Field(0.05, gt=0.0)
    """Sub-ray distances farther apart than this form separate echoes (pulse length)."""
    angle_jitter: float = Field(0.0, ge=0.0, le=0.5)
    """Each beam's true angle is off its nominal angle by a uniform draw of up to this many
    increments, new in every scan (encoder jitter); the scan still reports nominal angles."""
    reflectance_bias_m: float = Field(0.0, ge=-0.1, le=0.1)
    """Range added on a surface of reflectance 0 (scaled by 1 − reflectance): dark paint
    reads long (or short) on many time-of-flight scanners."""
    incidence_bias_m: float = Field(0.0, ge=-0.1, le=0.1)
    """Range added at grazing incidence (scaled by 1 − |cos incidence|)."""
    range_noise_per_m: float = Field(0.0, ge=0.0, le=0.05)
    """Range noise grows with range: σ(r) = range_sigma + this · r."""

    @property
    def per_scan(self) -> bool:
        """True when every scan of a view is cast anew (jitter or random echo choice)."""
        return self.angle_jitter > 0.0 or self.edge_response == "mixed"

    @property
    def is_default(self) -> bool:
        return self == LaserModel()
