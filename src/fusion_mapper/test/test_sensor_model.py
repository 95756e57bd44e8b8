"""The inverse sonar model against values worked by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_mapper.reference import reference_evidence
from fusion_mapper.sensor_model import SonarModel, evidence

FOV = math.radians(30.0)


def test_evidence_by_hand():
    m = SonarModel(k_e=0.6, k_o=0.9, delta_r=0.2)
    # on the axis (h = 1), r = 2: free well before r - dr = 1.8 -> m_E = k_E = 0.6, m_O = 0
    assert evidence(m, 1.0, 0.0, 2.0, FOV) == (pytest.approx(0.0), pytest.approx(0.6))
    # rho = 1.9: m_E = 0.6 * ((2 - 1.9)/0.2)^2 = 0.6 * 0.25 = 0.15; m_O = 0.9 * ((0.2 - 0.1)/0.2)^2 = 0.225
    mo, me = evidence(m, 1.9, 0.0, 2.0, FOV)
    assert me == pytest.approx(0.15) and mo == pytest.approx(0.225)
    # rho = r: m_O = k_O = 0.9, m_E = 0; rho = 2.1: m_O = 0.9 * 0.25 = 0.225; beyond r + dr: nothing
    assert evidence(m, 2.0, 0.0, 2.0, FOV) == (pytest.approx(0.9), pytest.approx(0.0))
    assert evidence(m, 2.1, 0.0, 2.0, FOV)[0] == pytest.approx(0.225)
    assert evidence(m, 2.25, 0.0, 2.0, FOV) == (0.0, 0.0)
    # angular factor: t = 7.5 deg = w/4 -> h = 1 - (2 * 7.5/30)^2 = 0.75: m_E = 0.6 * 0.75 = 0.45
    assert evidence(m, 1.0, math.radians(7.5), 2.0, FOV)[1] == pytest.approx(0.45)
    # outside the cone: nothing
    assert evidence(m, 1.0, math.radians(16.0), 2.0, FOV) == (0.0, 0.0)


def test_the_model_cone_is_fov_scale_of_the_field_of_view():
    m = SonarModel(k_e=0.6, k_o=0.9, delta_r=0.2, fov_scale=0.5)
    # model cone 15 deg: t = 3.75 deg = w'/4 -> h = 0.75 (as 7.5 deg in the full 30 deg cone)
    assert evidence(m, 1.0, math.radians(3.75), 2.0, FOV)[1] == pytest.approx(0.45)
    assert evidence(m, 2.0, math.radians(3.75), 2.0, FOV)[0] == pytest.approx(0.9 * 0.75)
    # 8 deg is inside the sensor's cone but outside the model's: nothing
    assert evidence(m, 1.0, math.radians(8.0), 2.0, FOV) == (0.0, 0.0)
    assert evidence(SonarModel(k_e=0.6), 1.0, math.radians(8.0), 2.0, FOV)[1] > 0.0


def test_profiles_attenuation_and_no_echo():
    par = SonarModel(k_e=0.6, k_o=0.9, delta_r=0.2, occupancy_profile='parabolic')
    # parabolic: m_O = 0.9 * (1 - (0.1/0.2)^2) = 0.675 at |rho - r| = 0.1
    assert evidence(par, 2.1, 0.0, 2.0, FOV)[0] == pytest.approx(0.675)
    att = SonarModel(k_e=0.6, k_o=0.9, delta_r=0.2, visibility_range=3.0)
    # a(rho) = (1 + tanh(2 (3 - 1)))/2 = (1 + tanh 4)/2 = 0.999665 at rho = 1
    assert evidence(att, 1.0, 0.0, 5.0, FOV)[1] == pytest.approx(0.6 * (1 + math.tanh(4.0)) / 2)
    m = SonarModel(k_e=0.6)
    # +inf: emptiness up to max range, no occupancy
    assert evidence(m, 9.9, 0.0, np.inf, FOV, max_range=10.0) == (pytest.approx(0.0), pytest.approx(0.6))
    assert evidence(m, 10.1, 0.0, np.inf, FOV, max_range=10.0) == (0.0, 0.0)
    # a reading at exactly max_range is "no echo": it never marks
    assert evidence(m, 10.0, 0.0, 10.0, FOV, max_range=10.0)[0] == 0.0
    off = SonarModel(k_e=0.6, clear_on_max_reading=False)
    assert evidence(off, 5.0, 0.0, np.inf, FOV, max_range=10.0) == (0.0, 0.0)


def test_measures_never_exceed_one_and_match_the_reference():
    rng = np.random.default_rng(2)
    for k_e, k_o, profile in ((1.0, 1.0, 'cusp'), (0.95, 0.4, 'parabolic'), (0.3, 1.0, 'cusp')):
        m = SonarModel(k_e=k_e, k_o=k_o, delta_r=0.3, occupancy_profile=profile)
        rho = rng.uniform(0, 6, 20000)
        t = rng.uniform(-0.3, 0.3, 20000)
        r = rng.uniform(0.2, 5, 20000)
        mo, me = evidence(m, rho, t, r, FOV)
        assert (mo >= 0).all() and (me >= 0).all() and (mo + me <= 1.0 + 1e-12).all()   # eq. 2
        cells = zip(rho[:500], t[:500], r[:500], strict=True)
        ref = np.array([reference_evidence(m, a, b, c, True, FOV / 2) for a, b, c in cells])
        assert np.allclose(ref[:, 0], mo[:500], atol=1e-15) and np.allclose(ref[:, 1], me[:500], atol=1e-15)


def test_bad_parameters_name_the_parameter():
    for kwargs, name in (({'k_e': 1.2}, 'k_e'), ({'k_o': -0.1}, 'k_o'), ({'delta_r': 0.0}, 'delta_r'),
                         ({'occupancy_profile': 'box'}, 'occupancy_profile'),
                         ({'visibility_range': -1.0}, 'visibility_range'), ({'fov_scale': 0.0}, 'fov_scale'),
                         ({'fov_scale': 1.5}, 'fov_scale'), ({'fov_scale': math.nan}, 'fov_scale')):
        with pytest.raises(ValueError, match=name):
            SonarModel(**kwargs)
