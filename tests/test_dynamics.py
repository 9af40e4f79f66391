"""Physics checks of the generated dynamics (section 2.3): independent routes, not snapshots."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from spatialpend_cli.model import dynamics as dy
from spatialpend_cli.model.kinematics import LinkLengths, acceleration_terms, loop_closure, velocity_coefficients

TABLE_1 = dy.PlantParams(
    links=LinkLengths(0.3, 0.1, 0.35, 0.2), branch=1,
    m2=0.08783, m3=0.22421, m4=0.14778, m5=0.29133,
    I2z=32013.27e-9, I3z=2875910.82e-9, I4z=183814.49e-9,
    pendulum_mass=0.057, pendulum_length=0.4, pendulum_com_distance=0.2,
    pendulum_inertia=(1293944.167e-9, 1310147.04e-9, 23001.97e-9),
)
# Exercise every parameter path: a pivot mass and a centre of mass off Lp/2.
LOADED = replace(TABLE_1, pivot_mass=0.03, pendulum_com_distance=0.23)


def random_states(n: int, seed: int, tilt: float = 1.0):
    """Reachable (q, q') pairs over the paper's joint space (complete for these lengths)."""
    rng = np.random.default_rng(seed)
    q = np.column_stack([
        rng.uniform(0.0, 2 * np.pi, n), rng.uniform(-0.3, 0.3, n),
        rng.uniform(-tilt, tilt, n), rng.uniform(-tilt, tilt, n),
    ])
    qd = rng.normal(0.0, [2.0, 0.3, 2.0, 2.0], (n, 4))
    return q, qd


def test_config_matches_table_1(default_config):
    assert default_config.plant_params() == TABLE_1


def test_branch_angles_at_equilibrium():
    theta3, theta4, valid = loop_closure(np.pi / 2, 0.0, TABLE_1.links)
    assert valid and math.degrees(theta3) == pytest.approx(163.97, abs=0.01)
    assert math.degrees(theta4) == pytest.approx(100.48, abs=0.01)


@pytest.mark.parametrize("params", [TABLE_1, LOADED])
def test_mass_matrix_symmetric_positive_definite(params):
    q, _ = random_states(300, seed=1, tilt=np.pi)
    M = dy.mass_matrix(q, params)
    assert np.all(dy.configuration_valid(q, params))
    np.testing.assert_array_equal(M, np.swapaxes(M, -1, -2))
    assert np.all(np.linalg.eigvalsh(M) > 0)


def test_loop_terms_match_kinematics():
    q, qd = random_states(50, seed=2)
    a3, b3, a4, b4, k3, k4 = dy.loop_rates(q, qd, TABLE_1)
    theta3, theta4, _ = loop_closure(q[:, 0], q[:, 1], TABLE_1.links)
    expected = velocity_coefficients(q[:, 0], theta3, theta4, TABLE_1.links)
    for ours, theirs in zip((a3, b3, a4, b4), expected):
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12)
    c3, c4 = acceleration_terms(q[:, 0], theta3, theta4, qd[:, 0], qd[:, 1], TABLE_1.links)
    np.testing.assert_allclose(k3, c3, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(k4, c4, rtol=1e-10, atol=1e-10)


def _skew_to_vector(W):
    return np.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], -1) / 2


@pytest.mark.parametrize("params", [TABLE_1, LOADED])
def test_energy_from_finite_differenced_body_motion(params):
    """T from each body's CoM velocity and angular velocity (positions differenced along q + q' t)."""
    q, qd = random_states(40, seed=3)
    h = 1e-5
    plus, minus, now = (dy.body_poses(q + s * h * qd, params) for s in (1.0, -1.0, 0.0))
    Ipx, Ipy, Ipz = params.pendulum_inertia
    bodies = {  # name: (mass, principal inertias in the body frame)
        "link2": (params.m2, (0, 0, params.I2z)),
        "link3": (params.m3 + params.pivot_mass, (0, 0, params.I3z)),
        "link4": (params.m4, (0, 0, params.I4z)),
        "slider": (params.m5, (0, 0, 0)),
        "pendulum": (params.pendulum_mass, (Ipx, Ipy, Ipz)),
    }
    kinetic = np.zeros(len(q))
    for name, (mass, inertia) in bodies.items():
        v = (plus[name].position - minus[name].position) / (2 * h)
        R_dot = (plus[name].rotation - minus[name].rotation) / (2 * h)
        R = now[name].rotation
        omega_body = _skew_to_vector(np.swapaxes(R, -1, -2) @ R_dot)
        kinetic += 0.5 * mass * np.sum(v * v, -1) + 0.5 * np.sum(np.asarray(inertia) * omega_body**2, -1)
    T, V = dy.energy(q, qd, params)
    np.testing.assert_allclose(T, kinetic, rtol=1e-8)
    height = now["pendulum"].position[:, 2]
    np.testing.assert_allclose(V, params.pendulum_mass * params.gravity * height, rtol=1e-12, atol=1e-15)


def _central(f, x, direction, h):
    """Fourth-order central difference of f along `direction` at x."""
    return (-f(x + 2 * h * direction) + 8 * f(x + h * direction)
            - 8 * f(x - h * direction) + f(x - 2 * h * direction)) / (12 * h)


@pytest.mark.parametrize("params", [TABLE_1, LOADED])
def test_bias_forces_against_lagrangian_of_energy(params):
    """C = d/dt(dT/dq') - dT/dq + dV/dq along q(t) = q + q' t (q'' = 0), all from `energy`."""
    q, qd = random_states(20, seed=4)
    eye = np.eye(4)

    def kinetic(qq, rates):
        return dy.energy(qq, rates, params)[0]

    def momentum(qq, rates):  # dT/dq' (T is quadratic in q', so a central difference is exact)
        return np.stack([(kinetic(qq, rates + e) - kinetic(qq, rates - e)) / 2 for e in eye], -1)

    h = 1e-4
    along = np.stack([_central(lambda x: momentum(x, qd)[:, i], q, qd, h) for i in range(4)], -1)
    dT_dq = np.stack([_central(lambda x: kinetic(x, qd), q, e, h) for e in eye], -1)
    dV_dq = np.stack([_central(lambda x: dy.energy(x, qd, params)[1], q, e, h) for e in eye], -1)
    expected = along - dT_dq + dV_dq
    C = dy.bias_forces(q, qd, params)
    scale = np.max(np.abs(expected), axis=-1, keepdims=True)
    assert np.max(np.abs(C - expected) / scale) < 1e-6


def test_energy_conserved_without_input():
    q0 = np.array([1.2, 0.05, 0.15, -0.1])
    qd0 = np.array([1.5, -0.2, 0.8, 0.5])

    def rhs(_t, x):
        return np.concatenate([x[4:], dy.forward_dynamics(x[:4], x[4:], np.zeros(2), TABLE_1)])

    sol = solve_ivp(rhs, (0.0, 1.0), np.concatenate([q0, qd0]), method="DOP853",
                    rtol=1e-10, atol=1e-12, dense_output=False, t_eval=np.linspace(0, 1, 51))
    assert sol.success
    q, qd = sol.y[:4].T, sol.y[4:].T
    assert np.all(dy.configuration_valid(q, TABLE_1))
    assert np.ptp(q[:, 2]) > 0.5          # the pendulum really moves (falls) during the run
    T, V = dy.energy(q, qd, TABLE_1)
    E = T + V
    drift = np.max(np.abs(E - E[0])) / (np.abs(T[0]) + np.abs(V[0]))
    assert drift < 1e-8


@pytest.mark.parametrize("q_eq", [dy.EQUILIBRIUM_Q, (1.0, 0.1, 0.0, 0.0), (4.0, -0.2, 0.0, 0.0)])
@pytest.mark.parametrize("params", [TABLE_1, LOADED])
def test_linearize_matches_finite_differences(q_eq, params):
    A, B = dy.linearize(params, q_eq)
    x0 = np.concatenate([q_eq, np.zeros(4)])

    def f(x, u):
        return np.concatenate([x[..., 4:], dy.forward_dynamics(x[..., :4], x[..., 4:], u, params)], -1)

    h = 1e-5
    A_fd = np.column_stack([(f(x0 + h * e, np.zeros(2)) - f(x0 - h * e, np.zeros(2))) / (2 * h) for e in np.eye(8)])
    B_fd = np.column_stack([(f(x0, h * e) - f(x0, -h * e)) / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-6 * np.abs(A).max())
    np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-6 * np.abs(B).max())


@pytest.mark.parametrize("params", [TABLE_1, LOADED])
def test_potential_hessian_is_the_rest_stiffness_of_the_bias_forces(params):
    """At rest C(q, 0) = dV/dq, so dC/dq there is d2V/dq2, tilted or not."""
    q, _ = random_states(6, seed=10)
    rest = np.zeros_like(q)
    dC_dq = np.stack([_central(lambda x: dy.bias_forces(x, rest, params), q, e, 1e-4) for e in np.eye(4)], -1)
    np.testing.assert_allclose(dy.potential_hessian(q, params), dC_dq, rtol=1e-8, atol=1e-10)


def test_linearize_rejects_non_equilibrium():
    with pytest.raises(ValueError, match="equilibrium"):
        dy.linearize(TABLE_1, (np.pi / 2, 0.0, 0.1, 0.0))


def test_linearize_rejects_an_equilibrium_the_loop_cannot_reach():
    from dataclasses import replace

    short_link_4 = replace(TABLE_1, links=replace(TABLE_1.links, L4=0.01))
    with pytest.raises(ValueError, match="cannot close"):
        dy.linearize(short_link_4, dy.EQUILIBRIUM_Q)


def test_linearization_sign_pattern_matches_paper():
    """NOTES item 1: every sign and zero of the published A, B at x_e is reproduced."""
    from spatialpend_cli.model.linearize import PAPER_A, PAPER_B

    A, B = dy.linearize(TABLE_1)
    np.testing.assert_array_equal(np.sign(A), np.sign(PAPER_A))
    np.testing.assert_array_equal(np.sign(B), np.sign(PAPER_B))
    assert np.all(A[4:, :2] == 0) and np.all(A[4:, 4:] == 0)      # exact zeros: no damping, horizontal linkage


@pytest.mark.parametrize("q_a", [(np.pi / 2, 0.0), (2.5, -0.15)])
@pytest.mark.parametrize("axis, inertia_index", [(2, 0), (3, 1)])
def test_locked_linkage_pendulum_growth_rate(q_a, axis, inertia_index):
    """theta2, s5 held: q_p'' = -M_pp^-1 C_p, small-angle growth rate sqrt(m g l / (I + m l^2)), l = Lp/2."""
    eps = 1e-6
    rates = []
    for sign in (1.0, -1.0):
        q = np.array([*q_a, 0.0, 0.0])
        q[axis] = sign * eps
        part = dy.partition(q, np.zeros(4), TABLE_1)
        rates.append(-np.linalg.solve(part.M_pp, part.C_p)[axis - 2])
    stiffness = (rates[0] - rates[1]) / (2 * eps)       # d(q_p'')/d(q_p) on the same axis
    m, l = TABLE_1.pendulum_mass, TABLE_1.pendulum_length / 2
    inertia = TABLE_1.pendulum_inertia[inertia_index]
    assert math.sqrt(stiffness) == pytest.approx(math.sqrt(m * TABLE_1.gravity * l / (inertia + m * l * l)), rel=1e-6)


def test_mass_matrix_against_usable_appendix_entries():
    """NOTES item 6: m22 (with its missing 0.25), m23, m24, m33, m34, m44 and -m13 of the Appendix."""
    q, _ = random_states(50, seed=5)
    p = TABLE_1
    L2, L3, L4 = p.links.L2, p.links.L3, p.links.L4
    Ipx, Ipy, Ipz = p.pendulum_inertia
    m6, Lp = p.pendulum_mass, p.pendulum_length
    theta3, theta4, _ = loop_closure(q[:, 0], q[:, 1], p.links)
    a3, b3, a4, b4 = velocity_coefficients(q[:, 0], theta3, theta4, p.links)
    sa, ca, sb, cb = np.sin(q[:, 2]), np.cos(q[:, 2]), np.sin(q[:, 3]), np.cos(q[:, 3])
    c23 = np.cos(q[:, 0] - theta3)
    rot = Ipy * sa**2 + ca**2 * (Ipz * cb**2 + Ipx * sb**2)
    appendix = {
        (0, 2): -0.25 * ca * cb * (b3 * L3 * Lp * m6 + 2 * L2 * Lp * m6 * c23 + b3 * (4 * Ipx - 4 * Ipz + Lp**2 * m6) * sb),
        (1, 1): (a3**2 * p.I3z + a4**2 * p.I4z + 0.25 * a3**2 * L3**2 * p.m3 + p.m4 + 0.25 * a4**2 * L4**2 * p.m4
                 + p.m5 + a4 * L4 * p.m4 * np.cos(theta4)
                 + 0.25 * a3**2 * m6 * (Lp**2 * cb**2 * sa**2 + (L3 + Lp * sb) ** 2) + a3**2 * rot),
        (1, 2): -0.25 * a3 * ca * cb * (L3 * Lp * m6 + (4 * Ipx - 4 * Ipz + Lp**2 * m6) * sb),
        (1, 3): 0.25 * a3 * sa * (4 * Ipy + Lp**2 * m6 + L3 * Lp * m6 * sb),
        (2, 2): 0.125 * (4 * (Ipx + Ipz) + Lp**2 * m6 + (4 * Ipx - 4 * Ipz + Lp**2 * m6) * np.cos(2 * q[:, 3])),
        (2, 3): np.zeros(len(q)),
        (3, 3): np.full(len(q), Ipy + Lp**2 * m6 / 4),
    }
    M = dy.mass_matrix(q, p)
    for (i, j), value in appendix.items():
        np.testing.assert_allclose(M[:, i, j], value, rtol=1e-10, atol=1e-12, err_msg=f"m{i + 1}{j + 1}")


def test_batched_equals_single_state_and_broadcasts():
    q, qd = random_states(12, seed=6)
    tau = np.random.default_rng(7).normal(size=(12, 2))
    batch = dy.forward_dynamics(q.reshape(3, 4, 4), qd.reshape(3, 4, 4), tau.reshape(3, 4, 2), TABLE_1)
    single = np.array([dy.forward_dynamics(q[i], qd[i], tau[i], TABLE_1) for i in range(12)])
    np.testing.assert_allclose(batch.reshape(12, 4), single, rtol=1e-12)
    via_solve = np.linalg.solve(dy.mass_matrix(q, TABLE_1),
                                (np.pad(tau, ((0, 0), (0, 2))) - dy.bias_forces(q, qd, TABLE_1))[..., None])[..., 0]
    np.testing.assert_allclose(single, via_solve, rtol=1e-9)
    shared_input = dy.forward_dynamics(q, qd, np.zeros(2), TABLE_1)   # tau broadcast over the batch
    assert shared_input.shape == (12, 4)
    joint = np.random.default_rng(9).normal(size=(12, 2))               # torque on the pendulum joints
    with_joint = np.linalg.solve(dy.mass_matrix(q, TABLE_1),
                                 (np.hstack([tau, joint]) - dy.bias_forces(q, qd, TABLE_1))[..., None])[..., 0]
    np.testing.assert_allclose(dy.forward_dynamics(q, qd, tau, TABLE_1, joint), with_joint, rtol=1e-9)
    np.testing.assert_allclose(dy.forward_dynamics(q[0], qd[0], tau[0], TABLE_1, joint[0]), with_joint[0], rtol=1e-9)
    # a batch of one state takes the scalar path and keeps its batch axis
    np.testing.assert_allclose(dy.forward_dynamics(q[:1], qd[:1], tau[:1], TABLE_1), single[:1], rtol=1e-12)
    part = dy.partition(q[:1], qd[:1], TABLE_1)
    assert part.M_pa.shape == (1, 2, 2) and part.C_p.shape == (1, 2)
    np.testing.assert_allclose(dy.mass_matrix(q[:1], TABLE_1), dy.mass_matrix(q, TABLE_1)[:1], rtol=1e-12)


def test_partition_blocks_match_full_matrices():
    q, qd = random_states(5, seed=8)
    part = dy.partition(q, qd, TABLE_1)
    M, C = dy.mass_matrix(q, TABLE_1), dy.bias_forces(q, qd, TABLE_1)
    np.testing.assert_allclose(np.block([[part.M_aa, part.M_ap], [part.M_pa, part.M_pp]]), M, rtol=1e-14)
    np.testing.assert_allclose(np.concatenate([part.C_a, part.C_p], -1), C, rtol=1e-14)


def test_unreachable_states_give_nan_rows_without_warnings():
    q = np.array([[np.pi / 2, 0.0, 0.0, 0.0], [np.pi / 2, 0.9, 0.0, 0.0]])   # s5 = 0.9 m: loop open
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        qdd = dy.forward_dynamics(q, np.zeros((2, 4)), np.zeros((2, 2)), TABLE_1)
        single = dy.forward_dynamics(q[1], np.zeros(4), np.zeros(2), TABLE_1)
        T, V = dy.energy(q, np.ones((2, 4)), TABLE_1)
        valid = dy.configuration_valid(q, TABLE_1)
    assert np.all(np.isfinite(qdd[0])) and np.all(np.isnan(qdd[1])) and np.all(np.isnan(single))
    assert np.isnan(T[1]) and np.isnan(V[1]) and valid.tolist() == [True, False]


@pytest.mark.parametrize("scaling", ["uniform_rod", "constant"])
def test_with_pendulum_length(scaling):
    doubled = dy.with_pendulum_length(TABLE_1, 0.8, scaling)
    assert doubled.pendulum_length == 0.8 and doubled.pendulum_com_distance == pytest.approx(0.4)
    if scaling == "uniform_rod":
        assert doubled.pendulum_mass == pytest.approx(2 * 0.057)
        np.testing.assert_allclose(doubled.pendulum_inertia, np.array(TABLE_1.pendulum_inertia) * [8, 8, 2])
    else:
        assert doubled.pendulum_mass == TABLE_1.pendulum_mass
        assert doubled.pendulum_inertia == TABLE_1.pendulum_inertia


def test_generated_module_is_current():
    """The committed generated code is what the derivation produces (needs sympy, a generation-time tool)."""
    pytest.importorskip("sympy")
    from spatialpend_cli.model import _derive_dynamics

    assert _derive_dynamics.render() == _derive_dynamics.OUTPUT.read_text()


def test_per_run_plant_keeps_shared_parameters_floats_and_selects_rows(default_config):
    nominal = default_config.plant_params()
    assert dy.scaled_plant(nominal, {"m2": 1.0, "L3": 1.0}) == nominal
    plants = [dy.scaled_plant(nominal, {"pendulum_mass": f, "L3": g}) for f, g in [(1.0, 1.0), (1.1, 1.0), (0.9, 1.2)]]
    batch = dy.per_run_plant(plants)
    assert batch.is_per_run and not nominal.is_per_run and isinstance(batch.m2, float)
    np.testing.assert_array_equal(batch.pendulum_mass, [nominal.pendulum_mass * f for f in (1.0, 1.1, 0.9)])
    assert batch.select([2]) == plants[2]            # one run: plain floats again
    np.testing.assert_array_equal(batch.select(np.array([True, False, True])).links.L3, [plants[0].links.L3, plants[2].links.L3])
    q = np.tile(dy.EQUILIBRIUM_Q, (3, 1)) + np.array([0.0, 0.01, 0.05, -0.03])
    qd = np.full((3, 4), 0.2)
    batched = dy.forward_dynamics(q, qd, np.zeros((3, 2)), batch)
    for i, plant in enumerate(plants):
        np.testing.assert_allclose(batched[i], dy.forward_dynamics(q[i], qd[i], np.zeros(2), plant), rtol=1e-12)
    with pytest.raises(ValueError, match="branch"):
        dy.per_run_plant([nominal, replace(nominal, branch=-nominal.branch)])
    with pytest.raises(ValueError, match="unknown plant parameter"):
        dy.scaled_plant(nominal, {"mass": 1.1})
