"""The regressor form of the dynamics: Y pi against M q'' + C, its generated code, its base parameters."""

from __future__ import annotations

import numpy as np
import pytest

from spatialpend_cli.config import load_config
from spatialpend_cli.model import dynamics, regressor as rg


@pytest.fixture(scope="module")
def rig_plant():
    return load_config("spatialpend_cli/configs/rig.yaml").plant_params()     # friction on every joint


def test_regressor_times_standard_parameters_is_the_dynamics(rig_plant):
    """Y(q, q', q'') pi = M q'' + C - F_friction at random states (an independent route: the generated M, C)."""
    q, qd, qdd = rg.sample_states(rig_plant, 60, seed=3)
    pi = rg.standard_parameters(rg.physical_values(rig_plant))
    tau = np.einsum("nij,j->ni", rg.regressor(q, qd, qdd, rig_plant), pi)
    expected = (np.einsum("nij,nj->ni", dynamics.mass_matrix(q, rig_plant), qdd) + dynamics.bias_forces(q, qd, rig_plant)
                - dynamics.friction_force(qd, rig_plant.friction))
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_standard_jacobian_matches_finite_differences(rig_plant):
    values = rg.physical_values(rig_plant)
    J = rg.standard_jacobian(values)
    for j, name in enumerate(rg.PHYSICAL_NAMES):
        h = 1e-6 * max(abs(values[name]), 1e-3)
        up, down = dict(values), dict(values)
        up[name] += h
        down[name] -= h
        np.testing.assert_allclose((rg.standard_parameters(up) - rg.standard_parameters(down)) / (2 * h), J[:, j],
                                   atol=1e-7)


def test_base_parameters_name_the_combinations_of_table_1(default_config):
    """Link 2 turns about a fixed axis (m2 only as I2z + m2 L2^2/4); the point masses at O_j (link 3's and the
    pendulum's) are equivalent to masses at B and C, so m3 and the pendulum mass enter only in combination."""
    params = default_config.plant_params()
    base = rg.base_parameters(params)
    assert len(base.independent) == rg.N_STANDARD - 3
    assert set(base.dependent) == {"m2", "m30", "mp"}
    i2z = base.independent.index("I2z")
    assert base.K[i2z, base.dependent.index("m2")] == pytest.approx(params.links.L2**2 / 4, rel=1e-9)
    i3z = base.independent.index("I3z")
    assert base.K[i3z, base.dependent.index("mp")] == pytest.approx(-params.links.L3**2 / 4, rel=1e-9)
    assert "hp" in base.independent and "Jpx" in base.independent


def test_generated_regressor_is_current():
    """The committed generated code is what the derivation produces (needs sympy, a generation-time tool)."""
    pytest.importorskip("sympy")
    from spatialpend_cli.model import _derive_regressor

    assert _derive_regressor.render() == _derive_regressor.OUTPUT.read_text()
