"""The sensor model over listed cells, compiled: each cell's angle off the beam's axis, then its
(m_O, m_E) from :func:`~.sensor_model.cell_evidence`, in loops the compiler vectorises.

Narrow cones (half-angle up to SMALL_ATAN_LIMIT) take the angle from a short series and test the
cone with two products (:func:`narrow_angle`, the one copy of that test), as each line is listed
(:func:`lane_evidence`); wider ones call atan2, over the whole list, as the far-range attenuation
does (:func:`cell_list_evidence`, compiled only into kernels that may meet them: :func:`evaluate_list`).
Where the model needs no square root it takes none (:func:`free_model_at`, :func:`sqrt_below`):
bitwise the same numbers. No fast-math: every operation is IEEE.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.core.errors import TypingError
from numba.extending import overload

from .sensor_model import cell_evidence
from .tiles import along_index

LANES = 16                              # cells of a line listed (and evaluated) at once
SMALL_ATAN_LIMIT = math.radians(20.0)   # cones up to 40 degrees: the off-axis angle from a series
# a chunk is surely free when its squared distances are below ((1 - _FREE_MARGIN)(r - delta_r))^2, with
# r - delta_r > 1e-3 r: so far inside r - delta_r (over 1e5 rounding errors of r) that rho < r - delta_r and
# |rho - r| > delta_r hold in doubles too
_FREE_MARGIN = 1e-7


@njit(cache=True, inline='always')
def small_atan(z):
    """atan(z) for |z| <= tan(20 deg): Taylor series to z^23, Estrin's scheme (error < 1e-12 rad)."""
    x = z * z
    x2 = x * x
    x4 = x2 * x2
    x8 = x4 * x4
    b0 = (1.0 - x * (1.0 / 3.0)) + x2 * (1.0 / 5.0 - x * (1.0 / 7.0))
    b1 = (1.0 / 9.0 - x * (1.0 / 11.0)) + x2 * (1.0 / 13.0 - x * (1.0 / 15.0))
    b2 = (1.0 / 17.0 - x * (1.0 / 19.0)) + x2 * (1.0 / 21.0 - x * (1.0 / 23.0))
    return z * (b0 + x4 * b1 + x8 * b2)


@njit(cache=True, inline='always')
def narrow_angle(x, y, c, s, tan_hf):
    """(t, in_cone) of the offset (x, y) from the sensor of a narrow beam along (c, s) of
    half-angle atan(tan_hf): the angle off the axis from the series (clipped to the half-angle),
    and whether the offset lies inside the cone (in front, |across| <= along tan_hf)."""
    along = x * c + y * s
    across = y * c - x * s
    z = across / along if along > 0.0 else 0.0
    return small_atan(min(max(z, -tan_hf), tan_hf)), (along > 0.0) & (abs(across) <= along * tan_hf)


@njit(cache=True, inline='always')
def model_at(t, rho2, in_cone, inv_hf, reach2, inner2, r, echo, k_e, k_o, dr, inv_dr, profile):
    """(m_O, m_E) of a cell at angle t off the axis and squared distance rho2 (0 outside the beam)."""
    inside = in_cone & (rho2 <= reach2) & (rho2 >= inner2)
    m_o, m_e = cell_evidence(t, math.sqrt(rho2), r, echo, inv_hf, k_e, k_o, dr, inv_dr, profile)
    return (m_o if inside else 0.0), (m_e if inside else 0.0)


@njit(cache=True, inline='always')
def free_model_at(t, rho2, in_cone, inv_hf, reach2, inner2, k_e, k_o, limit2):
    """:func:`model_at`, bitwise, without the square root, where it reduces to g_O = 0 and g_E = 1
    up to rho2 <= limit2: a no-echo beam (rho < r is rho2 <= sqrt_below(r)), or an echo's cell
    known to lie nearer than r - delta_r by a margin (the kernel's free2; limit2 = inf)."""
    inside = in_cone & (rho2 <= reach2) & (rho2 >= inner2)
    q = t * inv_hf
    h = 1.0 - q * q
    g_e = 1.0 if rho2 <= limit2 else 0.0
    return (k_o * h * 0.0 if inside else 0.0), (k_e * h * g_e if inside else 0.0)


def sqrt_below(r: np.ndarray) -> np.ndarray:
    """For each r, the largest double x with sqrt(x) < r (IEEE sqrt is monotonic: sqrt(x) < r
    exactly when x <= it), -1 where there is none (r <= 0, NaN)."""
    r = np.asarray(r, dtype=np.float64)
    pos = r > 0.0
    with np.errstate(over='ignore', invalid='ignore'):
        x = np.where(pos, r * r, 0.0)            # within an ulp or two of the limit (inf past the largest)
        down = pos & (np.sqrt(x) >= r)
        while down.any():
            x[down] = np.nextafter(x[down], -math.inf)
            down &= np.sqrt(x) >= r
        up = pos & (np.sqrt(np.nextafter(x, math.inf)) < r)
        while up.any():
            x[up] = np.nextafter(x[up], math.inf)
            up &= np.sqrt(np.nextafter(x, math.inf)) < r
    return np.where(pos, x, -1.0)


def free_limits(r: np.ndarray, echo: np.ndarray, dr: float) -> tuple[np.ndarray, np.ndarray]:
    """(limit2, free2) of each beam for :func:`free_model_at`: a no-echo beam's exact rho2 limit
    (inf for an echo), and the squared distance below which an echo's cells are surely free
    (-1: none)."""
    near = (1.0 - _FREE_MARGIN) * (r - dr)
    return np.where(echo, math.inf, sqrt_below(r)), np.where(echo & (r - dr > 1e-3 * r), near * near, -1.0)


@njit(cache=True, nogil=True)
def cell_list_evidence(m_o, m_e, t, n, dx, dy, c, s, hf, tan_hf, wide, reach2, inner2, r, echo,
                       k_e, k_o, dr, profile, rho_v):
    """m_O, m_E (into m_o, m_e; t is scratch) of the n listed cells at offsets (dx[k], dy[k])
    from the sensor, 0 outside the beam, for a beam along (c, s).

    The off-axis angle comes from the series (cones up to 40 degrees) or, for wider cones, from
    atan2 in a loop of its own (a call: not vectorised); the far-range attenuation multiplies last.
    """
    inv_dr = 1.0 / dr
    inv_hf = 1.0 / hf
    if wide:
        for k in range(n):
            t[k] = math.atan2(dy[k] * c - dx[k] * s, dx[k] * c + dy[k] * s)
        for k in range(n):
            x = dx[k]
            y = dy[k]
            m_o[k], m_e[k] = model_at(t[k], x * x + y * y, abs(t[k]) <= hf, inv_hf, reach2, inner2, r, echo,
                                      k_e, k_o, dr, inv_dr, profile)
    else:
        for k in range(n):
            x = dx[k]
            y = dy[k]
            tk, in_cone = narrow_angle(x, y, c, s, tan_hf)
            m_o[k], m_e[k] = model_at(tk, x * x + y * y, in_cone, inv_hf, reach2, inner2, r, echo,
                                      k_e, k_o, dr, inv_dr, profile)
    if rho_v > 0.0:
        for k in range(n):
            att = 0.5 * (1.0 + math.tanh(2.0 * (rho_v - math.sqrt(dx[k] * dx[k] + dy[k] * dy[k]))))
            m_o[k] *= att
            m_e[k] *= att


@njit(cache=True, inline='always')
def lane_evidence(m_o, m_e, cell, at, base, along, tcols, g0, res, offset, v, by_rows, cone, k_e, k_o, dr,
                  profile):
    """Evidence and tiled position of LANES cells of a line from list position ``at`` on (a loop
    of constant length, vectorised whole): cell q lies at offset (g0 + q) res + offset along the
    line and v across it, at :func:`~.tiles.along_index` (base, along + q). The whole model, or its
    square-root-free form (:func:`free_model_at`) for a no-echo beam and for a chunk surely free
    (rho2 at its ends, a convex function's maximum, below the cone's free2)."""
    u_a = g0 * res + offset
    u_b = (g0 + (LANES - 1)) * res + offset
    free = not cone.echo or max(u_a * u_a, u_b * u_b) + v * v <= cone.free2
    for q in range(np.uint64(LANES)):
        u = (g0 + q) * res + offset
        x = u if by_rows else v
        y = v if by_rows else u
        tq, in_cone = narrow_angle(x, y, cone.c, cone.s, cone.tan_hf)
        rho2 = x * x + y * y
        if free:
            m_o[at + q], m_e[at + q] = free_model_at(tq, rho2, in_cone, cone.inv_hf, cone.reach2, cone.inner2,
                                                     k_e, k_o, cone.limit2)
        else:
            m_o[at + q], m_e[at + q] = model_at(tq, rho2, in_cone, cone.inv_hf, cone.reach2, cone.inner2, cone.r,
                                                cone.echo, k_e, k_o, dr, cone.inv_dr, profile)
        cell[at + q] = along_index(base, along + np.int64(q), tcols, by_rows)


def evaluate_list(any_cone, m_o, m_e, t, n, dx, dy, cone, k_e, k_o, dr, profile, rho_v):
    """:func:`cell_list_evidence` of the n listed cells for ``cone`` (kernel.Cone) when
    ``any_cone``, a compile-time constant; nothing (not even compiled) for kernels that only meet
    narrow cones without attenuation. Compiled code only."""
    raise NotImplementedError('evaluate_list is called from compiled code')


@overload(evaluate_list, prefer_literal=True, inline='always')
def _evaluate_list(any_cone, m_o, m_e, t, n, dx, dy, cone, k_e, k_o, dr, profile, rho_v):
    """The evaluation :func:`evaluate_list` names, chosen when its caller compiles."""
    if not isinstance(any_cone, types.BooleanLiteral):
        raise TypingError('evaluate_list needs any_cone as a compile-time constant')
    if not any_cone.literal_value:
        def nothing(any_cone, m_o, m_e, t, n, dx, dy, cone, k_e, k_o, dr, profile, rho_v):
            pass
        return nothing

    def evaluate(any_cone, m_o, m_e, t, n, dx, dy, cone, k_e, k_o, dr, profile, rho_v):
        cell_list_evidence(m_o, m_e, t, n, dx, dy, cone.c, cone.s, cone.hf, cone.tan_hf, cone.wide, cone.reach2,
                           cone.inner2, cone.r, cone.echo, k_e, k_o, dr, profile, rho_v)
    return evaluate
