"""A straightforward per-cell Python implementation of beam evidence and fusion.

It is the readable specification that the compiled grids are tested against (and the slow
baseline of the benchmark): every cell of every beam is visited in plain Python, its evidence
computed from the formulas of :mod:`fusion_mapper.sensor_model`, and the paper's pairwise rules
of :mod:`fusion_mapper.rules` applied reading after reading. Far too slow for real use.
"""
from __future__ import annotations

import math

import numpy as np

from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Kind, Readings

from . import rules
from .sensor_model import SonarModel


def reference_evidence(model: SonarModel, rho: float, t: float, r: float, echo: bool,
                       half_fov: float) -> tuple[float, float]:
    """(m_O, m_E) of one cell, written straight from the model's formulas."""
    if abs(t) > half_fov:
        return 0.0, 0.0
    h = 1.0 - (t / half_fov) ** 2
    if model.visibility_range is not None:
        h *= (1.0 + math.tanh(2.0 * (model.visibility_range - rho))) / 2.0
    dr = model.delta_r
    if not echo:
        return 0.0, (model.k_e * h if rho < r else 0.0)
    if rho < r - dr:
        g_e = 1.0
    elif rho < r:
        g_e = ((r - rho) / dr) ** 2
    else:
        g_e = 0.0
    d = abs(rho - r)
    if d > dr:
        g_o = 0.0
    elif model.occupancy_profile == 'cusp':
        g_o = ((dr - d) / dr) ** 2
    else:
        g_o = 1.0 - (d / dr) ** 2
    return model.k_o * h * g_o, model.k_e * h * g_e


def beam_cells(geometry: GridGeometry, model: SonarModel, x: float, y: float, yaw: float, r: float,
               echo: bool, half_fov: float) -> list[tuple[int, int, float, float]]:
    """(row, col, m_O, m_E) of every cell with evidence from one beam (cell centres in the beam)."""
    reach = r + model.delta_r if echo else r
    out = []
    for row in range(geometry.height):
        for col in range(geometry.width):
            cx = geometry.origin_x + (col + 0.5) * geometry.resolution
            cy = geometry.origin_y + (row + 0.5) * geometry.resolution
            rho = math.hypot(cx - x, cy - y)
            if rho > reach:
                continue
            t = math.atan2(cy - y, cx - x) - yaw
            t = (t + math.pi) % (2.0 * math.pi) - math.pi
            m_o, m_e = reference_evidence(model, rho, t, r, echo, half_fov)
            if m_o > 0.0 or m_e > 0.0:
                out.append((row, col, m_o, m_e))
    return out


def reference_fuse(rule: str, geometry: GridGeometry, readings: Readings, model: SonarModel,
                   dombi_lambda: float = 1.0, neighbour_safe: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Fuse readings one by one with the pairwise rules; returns (map, count)."""
    shape = geometry.shape
    a = np.zeros(shape)   # mu_E | P | m_O
    b = np.zeros(shape)   # mu_O |   | m_E
    if rule == 'bayes':
        a[:] = 0.5
    count = np.zeros(shape, dtype=np.int64)
    kinds = readings.kinds()
    scans: dict[int, list[int]] = {}
    for j in range(len(readings)):
        if kinds[j] == Kind.ECHO or (kinds[j] == Kind.NO_ECHO and model.clear_on_max_reading):
            scans.setdefault(int(readings.scan[j]), []).append(j)
    for members in scans.values():
        beams = {}
        for j in members:
            echo = bool(kinds[j] == Kind.ECHO)
            r = float(readings.range[j]) if echo else float(readings.max_range[j])
            beams[j] = beam_cells(geometry, model, float(readings.x[j]), float(readings.y[j]),
                                  float(readings.yaw[j]), r, echo,
                                  model.half_cone(float(readings.fov[j])))
        marked: dict[tuple[int, int], set[int]] = {}
        if neighbour_safe and len(members) > 1:
            for j, cells in beams.items():
                for row, col, m_o, _ in cells:
                    if m_o > 0.0:
                        marked.setdefault((row, col), set()).add(j)
        for j, cells in beams.items():
            for row, col, m_o, m_e in cells:
                if marked.get((row, col), set()) - {j}:
                    m_e = 0.0
                if m_o == 0.0 and m_e == 0.0:
                    continue
                count[row, col] += 1
                if rule == 'fuzzy_max':
                    a[row, col] = rules.union_max(a[row, col], m_e)
                    b[row, col] = rules.union_max(b[row, col], m_o)
                elif rule == 'fuzzy_dombi':
                    a[row, col] = rules.union_dombi(a[row, col], m_e, dombi_lambda)
                    b[row, col] = rules.union_dombi(b[row, col], m_o, dombi_lambda)
                elif rule == 'bayes':
                    a[row, col] = rules.bayes_update(a[row, col], rules.bayes_prior(m_o, m_e))
                else:
                    a[row, col], b[row, col] = rules.ds_combine(a[row, col], b[row, col], m_o, m_e)
    if rule in ('fuzzy_max', 'fuzzy_dombi'):
        return rules.fuzzy_map(b, a), count
    if rule == 'bayes':
        return a, count
    return rules.ds_map(a, b), count
