"""The inverse sonar model: occupancy m_O and emptiness m_E of every cell in a beam (eq. 2).

A reconstruction of the fuzzy model of Oriolo, Ulivi and Vendittelli that the paper defers to.
For a cell at distance rho from the sensor and angle t off the beam axis, a reading r and a
cone of full angle w:
    h(t)  = 1 - (2t/w)^2                     for |t| <= w/2 (0 outside the cone)
    m_E   = k_E h a(rho) * 1                 for rho < r - dr
                         * ((r - rho)/dr)^2  for r - dr <= rho < r
                         * 0                 for rho >= r
    m_O   = k_O h a(rho) * g(|rho - r|)      for |rho - r| <= dr (0 elsewhere), with
            g(d) = ((dr - d)/dr)^2  ('cusp', the default)  or  1 - (d/dr)^2  ('parabolic')
    a(rho) = (1 + tanh(2 (rho_v - rho))) / 2  far-range attenuation when visibility_range = rho_v
             is set, else 1.
The cone the model spreads a reading over is ``fov_scale`` times the sensor's field of view w
(``SonarModel.fov_scale``, 1 for a real sonar). With k_E, k_O <= 1 every cell has
m_O + m_E <= max(k_E, k_O) <= 1 (eq. 2). A reading with no echo
(+inf, or >= max_range) gives emptiness up to max_range and no occupancy when
clear_on_max_reading is on (as range_sensor_layer's option), and nothing otherwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numba import njit

from sonar_fusion_common.ring import POLAROID_FOV

PROFILES = ('cusp', 'parabolic')
FloatOrArray = TypeVar('FloatOrArray', float, np.ndarray)


@dataclass(frozen=True)
class SonarModel:
    """Every constant of the inverse sonar model (defaults chosen by the sweep in the README)."""

    k_e: float = 0.3
    k_o: float = 0.9
    delta_r: float = 0.25
    occupancy_profile: str = 'cusp'
    visibility_range: float | None = None
    clear_on_max_reading: bool = True
    fov_scale: float = 1.0          # the model's cone: this fraction of the sensor's field of view
    max_range: float | None = None  # beams cut here (an echo beyond clears to it); None: the sensor's own
    ray: bool = False               # a beam is a ray (its cells along the axis), not a cone (lasers)

    def __post_init__(self) -> None:
        for name in ('k_e', 'k_o'):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f'{name} must be in [0, 1], got {value}')
        if not (np.isfinite(self.delta_r) and self.delta_r > 0):
            raise ValueError(f'delta_r must be > 0 metres, got {self.delta_r}')
        if self.occupancy_profile not in PROFILES:
            raise ValueError(f'occupancy_profile must be one of {", ".join(PROFILES)}, '
                             f'got "{self.occupancy_profile}"')
        if not (np.isfinite(self.fov_scale) and 0.0 < self.fov_scale <= 1.0):
            raise ValueError(f'fov_scale must be in (0, 1], got {self.fov_scale}')
        if self.max_range is not None and not (np.isfinite(self.max_range) and self.max_range > 0):
            raise ValueError(f'max_range must be > 0 metres or None, got {self.max_range}')
        if self.visibility_range is not None and not (np.isfinite(self.visibility_range)
                                                      and self.visibility_range > 0):
            raise ValueError(f'visibility_range must be > 0 metres or None, got {self.visibility_range}')

    def half_cone(self, fov: FloatOrArray) -> FloatOrArray:
        """The half-angle of the model's cone for sensors of field of view ``fov`` (rad): the
        cone the model spreads a reading over is ``fov_scale`` of the field of view."""
        return fov / 2.0 * self.fov_scale

    @property
    def profile_id(self) -> int:
        """0 for 'cusp', 1 for 'parabolic' (the compiled kernels' code)."""
        return PROFILES.index(self.occupancy_profile)

    @property
    def rho_v(self) -> float:
        """The attenuation's visibility range, or 0.0 when attenuation is off."""
        return 0.0 if self.visibility_range is None else float(self.visibility_range)


@njit(cache=True, inline='always')
def cell_evidence(t, rho, r, echo, inv_hf, k_e, k_o, dr, inv_dr, profile):
    """(m_O, m_E) of a cell inside the model's cone, at angle ``t`` off the axis (|t| <= the
    half-angle, whose inverse is ``inv_hf``) and distance ``rho``, for a reading ``r``; ``echo``
    False: a no-echo beam clearing up to r = max_range. The one copy of the model: the fusion
    kernel evaluates it for every listed cell (the far-range attenuation multiplies afterwards)."""
    q = t * inv_hf
    h = 1.0 - q * q
    d = abs(rho - r)
    u = (dr - d) * inv_dr
    w = d * inv_dr
    g_o = (u * u if profile == 0 else 1.0 - w * w) if d <= dr else 0.0
    v = (r - rho) * inv_dr
    g_e = 1.0 if rho < r - dr else (v * v if rho < r else 0.0)
    if not echo:
        g_o = 0.0
        g_e = 1.0 if rho < r else 0.0
    return k_o * h * g_o, k_e * h * g_e


@njit(cache=True)
def _evidence_many(rho, t, r, echo, half_fov, k_e, k_o, dr, profile, rho_v):
    m_o = np.zeros(rho.shape[0])
    m_e = np.zeros(rho.shape[0])
    inv_dr = 1.0 / dr
    for i in range(rho.shape[0]):
        if abs(t[i]) <= half_fov[i]:
            m_o[i], m_e[i] = cell_evidence(t[i], rho[i], r[i], echo[i], 1.0 / half_fov[i], k_e, k_o, dr, inv_dr,
                                           profile)
            if rho_v > 0.0:
                att = 0.5 * (1.0 + math.tanh(2.0 * (rho_v - rho[i])))
                m_o[i] *= att
                m_e[i] *= att
    return m_o, m_e


def evidence(model: SonarModel, rho: np.ndarray, t: np.ndarray, r: np.ndarray | float,
             fov: np.ndarray | float = POLAROID_FOV, max_range: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """(m_O, m_E) for cells at distance ``rho`` and off-axis angle ``t`` of readings ``r``
    from sensors of field of view ``fov`` (the model's cone is ``model.fov_scale`` of it).

    ``r`` = +inf (or >= max_range) is a no-echo reading: emptiness up to max_range when
    ``model.clear_on_max_reading``, else nothing. Arrays broadcast together.
    """
    rho, t, r, fov = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (rho, t, r, fov)))
    shape = rho.shape
    echo = np.isfinite(r) & (r < max_range)
    r_eff = np.where(echo, r, max_range if model.clear_on_max_reading else 0.0)
    m_o, m_e = _evidence_many(rho.ravel(), t.ravel(), r_eff.ravel(), echo.ravel(), model.half_cone(fov.ravel()),
                              model.k_e, model.k_o, model.delta_r, model.profile_id, model.rho_v)
    return m_o.reshape(shape), m_e.reshape(shape)
