"""Oracle tests for kdm_sweep/simulate.py (paper §VII-B, Experiments 1-3).

Oracles, independent of the code under test:
- the linear loop written here in NumPy straight from (6), (19), (25)-(27) and SPEC §5
  (closed-form MC2E Jacobian at the tip: columns ``e_x × P, a2 × P, u`` over ``e_x, a2, 0``;
  contact ``p_c = P - c u``) and integrated with ``scipy.integrate.solve_ivp`` (DOP853,
  tight tolerances, piecewise between the kinks of the triangular w_d, which is also
  rewritten here from its documented definition);
- the spectral abscissa of the state matrix built here in NumPy (and that of
  ``closed_loop.force_state_matrix``) for the growth rate of Experiment 2;
- the quasi-static balance ``J^T w_d = J^T w_e`` of controller A with the clamp at H
  (paper, Fig. 16 and the text after it): on the spherical MC2E the point ``ρ u`` moves
  with ``ρ`` times the tip's angular part, so the transverse force at H is
  ``-d4 / (L - d4)`` times the desired one at P and the axial force equals it;
- exact structural facts: at P a point clamp exerts no moment, so ``S w_e = w_e`` and
  controllers A and B give identical traces (the paper's explanation of Exp. 1).
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jax.numpy as jnp

from kdm_sweep.physics import environment as cl
from kdm_sweep.apps import simulate as sm
from kdm_sweep.controllers import force as fc

from helpers import T_np, mc2e_J, mc2e_u

Q0 = np.array([0.2, -0.1, 0.08])
L = 0.35
KP, KI, BB = 0.6 * np.eye(3), np.eye(3), 50.0 * np.eye(3)
S_A = np.eye(6)
S_B = np.diag([1.0, 1, 1, 0, 0, 0])


@pytest.fixture(scope="module")
def out():
    return sm.simulate_experiments()


@pytest.fixture(scope="module")
def stiff():
    # same n_steps as the default: reuses the compiled simulator
    return sm.simulate_experiments(stiffness=1e4)


def idx(o, name):
    return list(o["scenario"]).index(name)


# ---- independent NumPy model (T_np, mc2e_u, mc2e_J: tests/helpers.py) -----
def axis(q):
    """Instrument axis u at q = (θ1, θ2, d4)."""
    return mc2e_u(q[0], q[1])


def jac_tip(q):
    """Closed-form tip Jacobian (base axes) at q = (θ1, θ2, d4): e_x × P, a2 × P, u over e_x, a2, 0."""
    return mc2e_J((q[0], q[1], 0.0, q[2]), active=("theta1", "theta2", "d4"))


def tri(t, period, phase):
    s = np.mod(t / period + phase, 1.0)
    return np.where(s < 0.5, 2 * s, 2 - 2 * s)


def w_desired(t, period=6.0):
    m = [1 + 2 * tri(t, period, ph) for ph in (0.0, 1 / 3, 2 / 3)]
    return np.array([-m[0], m[1], m[2], 0.0, 0.0, 0.0])


def numpy_loop(S, c, k_t, M):
    """rhs(t, x, wd_on) of the linear loop, and the output map, from the paper's equations."""
    J = jac_tip(Q0)
    T = T_np(-c * axis(Q0))
    Ke = np.diag([k_t] * 3 + [0.0] * 3)
    Jc = T @ J

    def w_e(dq):
        return T.T @ Ke @ Jc @ dq

    def rhs(t, x, wd_on):
        dq, qd, z = x[:3], x[3:6], x[6:]
        we = w_e(dq)
        tau_d = J.T @ S @ (wd_on * w_desired(t))
        tau_m = J.T @ S @ we
        tau_c = tau_d + KP @ (tau_d - tau_m) + KI @ z
        qdd = np.linalg.solve(M, tau_c - BB @ qd - J.T @ we)
        return np.concatenate([qd, qdd, tau_d - tau_m])

    def state_matrix():
        Ga, Gm = Jc.T @ Ke @ Jc, J.T @ S @ T.T @ Ke @ Jc
        Mi = np.linalg.inv(M)
        Z, I = np.zeros((3, 3)), np.eye(3)
        return np.block([[Z, I, Z], [-Mi @ (Ga + KP @ Gm), -Mi @ BB, Mi @ KI], [-Gm, Z, Z]])

    return rhs, w_e, J, state_matrix


def M0():
    return np.asarray(sm.paper_robot().inertia(jnp.asarray(Q0)))


# ---- tests -------------------------------------------------------------------
def test_layout(out):
    K, T = len(sm.SCENARIOS), len(out["time"])
    assert list(out["scenario"]) == ["exp1_A_P", "exp1_B_P", "exp2_A_H", "exp2_B_H", "exp3_A_H"]
    assert list(out["model"]) == ["linear", "nonlinear"]
    assert T == 4001 and out["time"][-1] == pytest.approx(40.0)
    for key in ("tau_d", "tau_meas", "tau_c", "q"):
        assert out[key].shape == (K, 2, T, 3)
    for key in ("w_d", "w_e"):
        assert out[key].shape == (K, 2, T, 6)
    for key in ("growth_rate", "max_force", "saturation_time"):
        assert out[key].shape == (K, 2)
    assert out["alpha"].shape == (K,)
    assert all(np.all(np.isfinite(out[k])) for k in ("tau_d", "tau_meas", "w_e", "q"))


def test_desired_wrench_matches_definition(out):
    t = out["time"]
    i = idx(out, "exp3_A_H")
    ref = np.stack([w_desired(tk) for tk in t])
    np.testing.assert_allclose(out["w_d"][i, 1], ref, atol=1e-12)
    f = ref[:, :3]
    assert f[:, 0].min() == pytest.approx(-3) and f[:, 0].max() == pytest.approx(-1)
    assert f[:, 1:].min() == pytest.approx(1) and f[:, 1:].max() == pytest.approx(3)
    assert np.all(out["w_d"][idx(out, "exp2_B_H")] == 0)


def test_input_matrix_derivation():
    """A x + E τ_d (documented in simulate.py) equals the paper-law rhs written in NumPy."""
    rng = np.random.default_rng(4)
    M = M0()
    for S, c in ((S_A, L), (S_B, L), (S_B, 0.0)):
        rhs, _, J, _ = numpy_loop(S, c, 1000.0, M)
        A = np.asarray(fc.force_state_matrix(
            jnp.asarray(J), jnp.asarray(M), jnp.asarray(BB), jnp.asarray(KP), jnp.asarray(KI),
            jnp.asarray(S), jnp.asarray(-c * axis(Q0)), cl.environment_matrix(1000.0, 0.0),
            cl.environment_matrix(0.0, 0.0)))
        E = np.asarray(sm.linear_input_matrix(jnp.asarray(M), jnp.asarray(KP)))
        for t in (0.3, 2.7):
            x = rng.standard_normal(9)
            tau_d = J.T @ S @ w_desired(t)
            np.testing.assert_allclose(A @ x + E @ tau_d, rhs(t, x, 1.0), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("name", ["exp3_A_H", "exp2_B_H"])
def test_linear_model_against_solve_ivp(out, name):
    i = idx(out, name)
    S = S_A if "_A_" in name else S_B
    rhs, w_e, J, _ = numpy_loop(S, L, 1000.0, M0())
    wd_on = 0.0 if name.startswith("exp2") else 1.0
    x = np.concatenate([1e-4 * np.ones(3) if name.startswith("exp2") else np.zeros(3), np.zeros(6)])
    t = out["time"]
    t_stop = 12.0
    xs = [x]
    for a in range(int(t_stop)):  # kinks of w_d at whole seconds
        sel = (t > a + 1e-9) & (t <= a + 1 + 1e-9)
        sol = solve_ivp(rhs, (a, a + 1), x, method="DOP853", t_eval=t[sel], args=(wd_on,),
                        rtol=1e-11, atol=1e-14)
        assert sol.success
        xs.append(sol.y.T)
        x = sol.y[:, -1]
    X = np.vstack(xs)
    n = len(X)
    q_ref = Q0 + X[:, :3]
    we_ref = np.stack([w_e(dq) for dq in X[:, :3]])
    taum_ref = we_ref @ S @ J  # rows: (J^T S w_e)^T
    # RK4 at dt = 10 ms: ~2e-5 of the peak (measured; 1/20 of that at 5 ms, fourth order)
    tol = 1e-4
    sim_dq = out["q"][i, 0, :n] - Q0
    np.testing.assert_allclose(sim_dq, q_ref - Q0, rtol=0, atol=tol * np.abs(q_ref - Q0).max())
    np.testing.assert_allclose(out["w_e"][i, 0, :n], we_ref, rtol=0, atol=tol * np.abs(we_ref).max())
    np.testing.assert_allclose(out["tau_meas"][i, 0, :n], taum_ref, rtol=0,
                               atol=tol * np.abs(taum_ref).max())


def test_exp1_controllers_identical_at_tip(out):
    """Point clamp at P: no moment at P, S w_e = w_e, so B behaves exactly as A (Exp. 1)."""
    a, b = idx(out, "exp1_A_P"), idx(out, "exp1_B_P")
    np.testing.assert_allclose(out["w_e"][a][..., 3:], 0.0, atol=1e-12)
    for key in ("q", "tau_meas", "tau_d", "w_e"):
        np.testing.assert_allclose(out[key][a], out[key][b], rtol=1e-9, atol=1e-12)


def tracking_rel_err(o, name, model, t_from=20.0):
    i = idx(o, name)
    w = o["time"] >= t_from
    e = o["tau_meas"][i, model, w] - o["tau_d"][i, model, w]
    return np.sqrt((e**2).mean(0)) / np.sqrt((o["tau_d"][i, model, w] ** 2).mean(0))


@pytest.mark.parametrize("name", ["exp1_B_P", "exp3_A_H"])
def test_exp1_exp3_bounded_and_tracking(out, stiff, name):
    i = idx(out, name)
    for m in (0, 1):
        assert out["alpha"][i] < 0
        assert np.isnan(out["saturation_time"][i, m])
        assert np.abs(out["tau_c"][i, m]).max() < sm.DEFAULT_TAU_MAX
        assert out["max_force"][i, m] < 6.0
        assert np.abs(out["q"][i, m] - Q0).max() < 0.05
        assert abs(out["growth_rate"][i, m]) < 0.05  # neither growing nor decaying: it tracks w_d
        err, err_stiff = tracking_rel_err(out, name, m), tracking_rel_err(stiff, name, m)
        # d4 (k_t along the axis) tracks within 2 % at k_t = 1000 N/m
        assert err[2] < 0.02
        if name == "exp3_A_H":
            assert np.all(err < 0.15)  # controller A: tau_meas -> tau_d
            assert np.all(err_stiff < 0.02)
        else:
            # at P, θ1, θ2 see only k_t d4² = 6.4 N·m/rad: slow mode -0.10 ± 0.34j, they lag;
            # a stiffer clamp tracks
            assert np.all(err[:2] < 0.5)
            assert np.all(err_stiff < 0.2)
            assert np.all(err_stiff[:2] < 0.6 * err[:2])


def test_exp2_B_at_H_diverges_at_the_spectral_abscissa(out):
    i = idx(out, "exp2_B_H")
    *_, state_matrix = numpy_loop(S_B, L, 1000.0, M0())
    alpha_np = np.linalg.eigvals(state_matrix()).real.max()
    assert alpha_np > 0.1
    assert out["alpha"][i] == pytest.approx(alpha_np, rel=1e-8)
    assert out["growth_rate"][i, 0] == pytest.approx(alpha_np, rel=0.02)
    assert out["growth_rate"][i, 1] == pytest.approx(alpha_np, rel=0.05)
    # the linear force keeps growing
    F = np.linalg.norm(out["w_e"][i, 0, :, :3], axis=-1)
    assert F[-1] > 1e3 * F[0]


def test_exp2_A_at_H_decays(out):
    i = idx(out, "exp2_A_H")
    *_, state_matrix = numpy_loop(S_A, L, 1000.0, M0())
    alpha_np = np.linalg.eigvals(state_matrix()).real.max()
    assert alpha_np < 0 and out["alpha"][i] == pytest.approx(alpha_np, rel=1e-8)
    for m in (0, 1):
        F = np.linalg.norm(out["w_e"][i, m, :, :3], axis=-1)
        assert F[-1] < 1e-6 * F[0]
        assert out["growth_rate"][i, m] < 0


def test_exp2_nonlinear_saturates_and_force_stops_growing(out):
    """Paper footnote 4: the measured force stabilises once the motor current saturates."""
    i = idx(out, "exp2_B_H")
    t = out["time"]
    tau_max = sm.DEFAULT_TAU_MAX
    tau_c = out["tau_c"][i, 1]
    assert np.abs(tau_c).max() == pytest.approx(tau_max)
    t_sat = out["saturation_time"][i, 1]
    assert np.isfinite(t_sat) and t_sat < t[-1] - 5.0
    F = np.linalg.norm(out["w_e"][i, 1, :, :3], axis=-1)
    late = t >= t_sat + 3.0
    assert F[late].max() - F[late].min() < 0.01 * F[late].max()  # plateau
    assert out["max_force"][i, 1] < 0.1 * out["max_force"][i, 0]  # linear model: unbounded
    # static balance at the plateau: J(q)^T w_e equals the (saturated) command
    q_end = jnp.asarray(out["q"][i, 1, -1])
    J_end = np.asarray(sm.paper_robot().jacobian(q_end, "tip", "base"))
    np.testing.assert_allclose(J_end.T @ out["w_e"][i, 1, -1], tau_c[-1], atol=1e-3 * tau_max)


@pytest.mark.parametrize("model", [0, 1])
def test_exp3_measured_force_opposes_desired(out, model):
    """Fig. 16: f_e at H is roughly opposite to f_d at P (transversely), equal along the axis."""
    i = idx(out, "exp3_A_H")
    w = out["time"] >= 10.0
    fd, fe = out["w_d"][i, model, w, :3], out["w_e"][i, model, w, :3]
    u = axis(Q0)
    Pp = np.eye(3) - np.outer(u, u)
    dfd, dfe = fd @ Pp - (fd @ Pp).mean(0), fe @ Pp - (fe @ Pp).mean(0)
    corr = (dfd * dfe).sum() / np.sqrt((dfd**2).sum() * (dfe**2).sum())
    assert corr < -0.85
    beta = (dfd * dfe).sum() / (dfd**2).sum()
    assert beta == pytest.approx(-Q0[2] / (L - Q0[2]), rel=0.15)
    ax = np.polyfit(fd @ u, fe @ u, 1)[0]
    assert ax == pytest.approx(1.0, rel=0.05)
    # component-wise: fx, fy are mostly transverse at q0 (u ≈ (0.10, 0.20, -0.98)) -> opposite;
    # fz is mostly axial -> same sign
    c = [np.corrcoef(fd[:, k], fe[:, k])[0, 1] for k in range(3)]
    assert c[0] < -0.5 and c[1] < -0.5 and c[2] > 0.5


def test_nonlinear_close_to_linear_for_small_motion(out):
    """Exps 1 and 3 move the robot by < 0.02 rad / 3 mm: both models agree to a few %,
    also with a rotational clamp stiffness (moments from vee(R R0^T) vs K_e J_c Δq)."""
    kr = sm.simulate_experiments(rotational_stiffness=5.0)
    for o in (out, kr):
        for name in ("exp1_A_P", "exp1_B_P", "exp3_A_H"):
            i = idx(o, name)
            we = o["w_e"][i]
            assert np.abs(we[0] - we[1]).max() < 0.05 * np.abs(we[0]).max()
    i = idx(kr, "exp1_B_P")
    assert np.abs(kr["w_e"][i, 1, :, 3:]).max() > 0.05  # the clamp now exerts moments at P
