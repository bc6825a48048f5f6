"""Coarse-mesh checks of the FE solver against closed forms (Segal, force balance).

Mesh 'coarse' = 8 elements across the channel + 2 levels of corner refinement.
Measured on that mesh (see README): p/2k = 1.027, sigma_m/(-k) = 1.025,
core-streamline strain medians per exit third 1.14-1.16.
"""
import numpy as np
import pytest

from ecap_fe.cases import (Geometry, ECAPSolver, make_material, make_mesh,
                           force_balance)
from ecap_fe.streamlines import trace_streamlines, aggregate_thirds, shear_plane_stats

SEGAL_STRAIN = 2 / np.sqrt(3)


@pytest.fixture(scope="module")
def segal():
    g = Geometry()
    m, _ = make_mesh(g, "coarse")
    core = make_material("segal", False)
    s = ECAPSolver(m, g, core, verbose=False)
    s.solve()
    return s


def test_segal_punch_pressure_within_3pct_of_2k(segal):
    k = 45e6 / np.sqrt(3)
    pp = segal.punch_pressure(segal.u, segal.p, segal.sy, segal.er)
    assert abs(pp / (2 * k) - 1) < 0.03, pp / (2 * k)
    # the plastic power int sigma':D must agree with the punch reaction force x V
    diss = segal.power(segal.u, segal.sy, segal.er) / (segal.V * segal.W)
    assert abs(diss / pp - 1) < 0.01


def test_segal_shear_plane_sigma_m_within_5pct_of_minus_k(segal):
    k = 45e6 / np.sqrt(3)
    sp = shear_plane_stats(segal)["core"]["plastic"]
    assert abs(sp["sigma_m"] / (-k) - 1) < 0.05, sp["sigma_m"] / (-k)
    # pure shear on the plane: eta = -1/sqrt(3), sigma_1 ~ 0
    assert abs(sp["eta"] + 1 / np.sqrt(3)) < 0.05
    assert abs(sp["s1_over_seq"]) < 0.05


def test_segal_strain_within_3pct_on_core_streamlines(segal):
    """Tolerance 3 %: the median strain of the core streamlines in each exit third,
    and the median over all lines, must be within 3 % of 2/sqrt(3).  Lines within
    one coarse element of a wall pass through the corner singularities and are only
    checked by the medians."""
    lines, _ = trace_streamlines(segal, n_lines=30)
    assert all(l["finished"] for l in lines)
    e = np.array([l["strain"] for l in lines])
    assert abs(np.median(e) / SEGAL_STRAIN - 1) < 0.03, np.median(e)
    th = aggregate_thirds(lines, segal.W)["core"]
    for name in ("floor", "middle", "inner"):
        assert abs(th[name]["strain_median"] / SEGAL_STRAIN - 1) < 0.03, (name, th[name])


def test_iron_can_sigma_m_within_10pct_of_force_balance():
    g = Geometry()
    m, _ = make_mesh(g, "coarse")
    core = make_material("mg", False)
    can = make_material("fe", False)
    s = ECAPSolver(m, g, core, can, 0.001, verbose=False)
    s.solve()
    fb = force_balance(core, can, 0.001, g.W)
    assert abs(fb / -124.4e6 - 1) < 1e-3
    sp = shear_plane_stats(s)["core"]["plastic"]
    assert abs(sp["sigma_m"] / fb - 1) < 0.10, (sp["sigma_m"], fb)
    # and it must differ clearly from the bare-billet value -k_Mg
    assert sp["sigma_m"] < -1.2 * core.pp / np.sqrt(3)
