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

import functools

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jax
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


@functools.lru_cache(maxsize=1)
def _M0():
    return np.asarray(jax.jit(sm.paper_robot().inertia)(jnp.asarray(Q0)))  # jitted: eager is slow


def M0():
    return _M0().copy()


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
        # jitted: eager JAX compiles every primitive on first use (~15 s here)
        A = np.asarray(jax.jit(fc.force_state_matrix)(
            jnp.asarray(J), jnp.asarray(M), jnp.asarray(BB), jnp.asarray(KP), jnp.asarray(KI),
            jnp.asarray(S), jnp.asarray(-c * axis(Q0)), cl.environment_matrix(1000.0, 0.0),
            cl.environment_matrix(0.0, 0.0)))
        E = np.asarray(jax.jit(sm.linear_input_matrix)(jnp.asarray(M), jnp.asarray(KP)))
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


# ============================================================================ the live switch,
# sampled-data control, the PI-output scale c, the sensor filter, time to saturation, the map
#
# More oracles, again independent of the code under test:
# - the loop of the paper law with the options written here in NumPy (``Loop``): the PI
#   output scaled by c, the first-order filter on the measured wrench, the selection switched
#   at t_switch with the state (z included) carried over, integrated by ``solve_ivp``
#   piecewise between the kinks of w_d and the switch; its state matrices are read off the
#   right-hand side (linear in the state for w_d = 0) by unit vectors;
# - the sampled loop as the exact ZOH recursion x_{k+1} = Φ x_k + Γ u_k, (Φ, Γ) from
#   ``scipy.linalg.expm`` of the augmented matrix, the PI law at the samples written here;
# - ``scipy.signal.lsim`` of the first-order filter driven by the simulated w_e;
# - the linear model's unstable mode: the command grows as e^{αt} (w·x_sw) C v, so it
#   reaches τ_max at t_sw + ln(τ_max / max|C v (w·x_sw)|) / α (v, w right/left eigenvectors).
#   The cruder ln(τ_max / |τ(t_sw)|) / α is ~2.7x short here: the kick projects weakly on
#   the mode (measured once: 15.3 s against 28.1 s at c = 1), so it is not used.

LIN_SCEN = ("exp1_A_P", "exp1_AB_P", "exp2_AB_H", "exp3_A_H", "exp3_AB_H")
T_CMP = 8.0  # s simulated and compared with the oracles (c = 3 makes B at H grow 0.84 /s)
LIN = dict(scenarios=LIN_SCEN, switch_times={"exp3": 1.0}, duration=T_CMP, models=("linear",))
T_SW = {"exp1_AB_P": 2.4, "exp2_AB_H": 0.6, "exp3_AB_H": 1.0}
DT = sm.DEFAULT_DT


def lin_run(**kw):
    """The linear model, five scenarios, 8 s at the default 10 ms step: one compiled
    simulator (linear only: cheap to run) for every call below."""
    return sm.simulate_experiments(**dict(LIN, **kw))


class Loop:
    """The linear loop at Q0 from the paper's law with the PI output scaled by ``scale`` and an
    optional first-order filter (``f_c`` Hz) on the measured wrench; state [Δq, q̇, z(, w_f)]."""

    def __init__(self, c, k_t, scale=1.0, f_c=None):
        self.J = jac_tip(Q0)
        T = T_np(-c * axis(Q0))
        Ke = np.diag([k_t] * 3 + [0.0] * 3)
        self.Jc = T @ self.J
        self.W = T.T @ Ke @ self.Jc  # w_e = W Δq
        self.M = M0()
        self.k_t = k_t
        self.Kp, self.Ki = scale * KP, scale * KI
        self.om = None if f_c is None else 2 * np.pi * f_c
        self.nx = 9 + (6 if self.om else 0)

    def rhs(self, t, x, S, wd_on):
        dq, qd, z = x[:3], x[3:6], x[6:9]
        we = self.W @ dq
        wm = x[9:] if self.om else we
        tau_d = self.J.T @ S @ (wd_on * w_desired(t))
        e = tau_d - self.J.T @ S @ wm
        tau_c = tau_d + self.Kp @ e + self.Ki @ z
        qdd = np.linalg.solve(self.M, tau_c - BB @ qd - self.J.T @ we)
        parts = [qd, qdd, e] + ([self.om * (we - x[9:])] if self.om else [])
        return np.concatenate(parts)

    def state_matrix(self, S):
        return np.stack([self.rhs(0.0, v, S, 0.0) for v in np.eye(self.nx)], axis=1)

    def command_matrix(self, S):
        """τ_cmd = C x for w_d = 0 (no filter)."""
        return np.hstack([-self.Kp @ self.J.T @ S @ self.W, np.zeros((3, 3)), self.Ki])

    def kick(self, f0):
        """Δq = p (1, 1, 1) of linearised contact force f0."""
        return f0 / np.linalg.norm(self.k_t * self.Jc[:3] @ np.ones(3)) * np.ones(3)

    def run(self, t, x0, t_sw, S_pre, S_post, wd_on, z_reset=False):
        """solve_ivp on the grid t, piecewise between whole seconds and the switch."""
        brk = sorted(set(np.arange(0.0, t[-1] + 1e-9, 1.0)) | {t_sw, t[-1]})
        xs, x = [x0[None]], np.asarray(x0, float)
        for a, b in zip(brk[:-1], brk[1:]):
            if b <= a:
                continue
            S = S_pre if a < t_sw - 1e-12 else S_post
            if z_reset and abs(a - t_sw) < 1e-12:
                x = x.copy()
                x[6:9] = 0.0
            sel = (t > a + 1e-9) & (t <= b + 1e-9)
            sol = solve_ivp(self.rhs, (a, b), x, method="DOP853", t_eval=t[sel], args=(S, wd_on),
                            rtol=1e-11, atol=1e-14)
            assert sol.success
            xs.append(sol.y.T)
            x = sol.y[:, -1]
        return np.vstack(xs)

    def zoh(self, Ts):
        """(Φ, Γ) of the plant [Δq; q̇] with input u, exact ZOH (expm of the augmented matrix)."""
        from scipy.linalg import expm

        Mi = np.linalg.inv(self.M)
        Ap = np.block([[np.zeros((3, 3)), np.eye(3)], [-Mi @ self.J.T @ self.W, -Mi @ BB]])
        Bp = np.vstack([np.zeros((3, 3)), Mi])
        E = expm(np.block([[Ap, Bp], [np.zeros((3, 9))]]) * Ts)
        return E[:6, :6], E[:6, 6:]

    def sampled(self, Ts, delay, n, x0, t_sw, S_pre, S_post, wd_on):
        """The sampled loop at t_k = k Ts: u_k = τ_d + Kp e_k + Ki z_k, z_{k+1} = z_k + Ts e_k,
        applied u_k (or u_{k-1}) held. Returns (Δq_k, applied command_k)."""
        Phi, Gam = self.zoh(Ts)
        xp, z, u_prev = np.concatenate([x0, np.zeros(3)]), np.zeros(3), np.zeros(3)
        dqs, us = [], []
        for k in range(n):
            t = k * Ts
            S = S_pre if t < t_sw - 1e-12 else S_post
            tau_d = self.J.T @ S @ (wd_on * w_desired(t))
            e = tau_d - self.J.T @ S @ self.W @ xp[:3]
            u = tau_d + self.Kp @ e + self.Ki @ z
            z = z + Ts * e
            v = u_prev if delay else u
            u_prev = u
            dqs.append(xp[:3])
            us.append(v)
            xp = Phi @ xp + Gam @ v
        return np.array(dqs), np.array(us)

    def sampled_matrix(self, Ts, delay, S):
        """One step of the sampled loop (w_d = 0) on [x_p; z; u_prev], applied to unit vectors."""
        Phi, Gam = self.zoh(Ts)
        cols = []
        for v in np.eye(12 if delay else 9):
            xp, z = v[:6], v[6:9]
            e = -self.J.T @ S @ self.W @ xp[:3]
            u = self.Kp @ e + self.Ki @ z
            applied = v[9:12] if delay else u
            col = [Phi @ xp + Gam @ applied, z + Ts * e] + ([u] if delay else [])
            cols.append(np.concatenate(col))
        return np.stack(cols, axis=1)


def modal_time(A, C, x_sw, tau_max=sm.DEFAULT_TAU_MAX):
    """ln(τ_max / max|C v (w·x_sw)|) / α for the unstable mode (α, v, w) of A."""
    lam, V = np.linalg.eig(A)
    k = int(np.argmax(lam.real))
    assert abs(lam[k].imag) < 1e-9 and lam[k].real > 0
    amp = np.abs(C @ V[:, k] * (np.linalg.inv(V)[k] @ x_sw)).max()
    return float(np.log(tau_max / amp) / lam[k].real)


@pytest.fixture(scope="module")
def lin_filtered():
    return lin_run(scale=3.0, filter_cutoff=5.0)


@pytest.mark.parametrize("name", ["exp3_AB_H", "exp2_AB_H"])
def test_switch_scale_filter_against_solve_ivp(lin_filtered, name):
    """Live switch A -> B with z carried over, c = 3, 5 Hz filter on w_e: the linear loop."""
    o = lin_filtered
    i = idx(o, name)
    t_sw = T_SW[name]
    assert o["switch_time"][i] == pytest.approx(t_sw)
    loop = Loop(L, 1000.0, scale=3.0, f_c=5.0)
    wd_on = 0.0 if name.startswith("exp2") else 1.0
    dq0 = 1e-4 * np.ones(3) if name.startswith("exp2") else np.zeros(3)
    x0 = np.concatenate([dq0, np.zeros(6), loop.W @ dq0])  # the filter starts at w_e(0)
    n = int(round(T_CMP / DT)) + 1
    t = o["time"][:n]
    X = loop.run(t, x0, t_sw, S_A, S_B, wd_on)
    scale_q = np.abs(X[:, :3]).max()
    tol = 1e-4  # RK4 at dt = 10 ms (the module's ~2e-5 of the peak)
    np.testing.assert_allclose(o["q"][i, 0, :n] - Q0, X[:, :3], rtol=0, atol=tol * scale_q)
    np.testing.assert_allclose(o["z"][i, 0, :n], X[:, 6:9], rtol=0, atol=tol * np.abs(X[:, 6:9]).max())
    np.testing.assert_allclose(o["w_meas"][i, 0, :n], X[:, 9:], rtol=0, atol=tol * np.abs(X[:, 9:]).max())
    # the other side: resetting z at the switch gives a visibly different trace
    Xr = loop.run(t, x0, t_sw, S_A, S_B, wd_on, z_reset=True)
    assert np.abs(Xr[:, :3] - X[:, :3]).max() > 100 * tol * scale_q
    # loop rates with the filter's states: numpy eigenvalues of the matrix read off the rhs
    assert o["alpha"][i] == pytest.approx(np.linalg.eigvals(loop.state_matrix(S_B)).real.max(), rel=1e-8)
    assert o["alpha_before"][i] == pytest.approx(np.linalg.eigvals(loop.state_matrix(S_A)).real.max(), rel=1e-8)
    assert np.isnan(o["alpha_sampled"][i])


def test_filter_against_scipy_lsim(lin_filtered):
    """w_meas is w_e through 1/(1 + s/ω_c), ω_c = 2π 5 Hz, started at w_e(0)."""
    from scipy import signal

    o = lin_filtered
    om = 2 * np.pi * 5.0
    sys1 = signal.StateSpace([[-om]], [[om]], [[1.0]], [[0.0]])
    n = int(round(T_CMP / DT)) + 1
    for name in ("exp3_A_H", "exp2_AB_H"):
        i = idx(o, name)
        for m in (0,):
            we, wm, t = o["w_e"][i, m, :n], o["w_meas"][i, m, :n], o["time"][:n]
            for k in range(3):
                _, y, _ = signal.lsim(sys1, we[:, k], t, X0=[we[0, k]])
                # lsim interpolates w_e linearly between the 10 ms samples: an input error of at
                # most max|Δ²w_e| / 8 (a unit-gain filter passes no more of it)
                bound = np.abs(np.diff(we[:, k], 2)).max() / 8
                np.testing.assert_allclose(wm[:, k], y, rtol=0, atol=bound + 1e-6 * np.abs(we[:, k]).max())
            assert np.abs(wm - we).max() > 2e-2 * np.abs(we).max()  # it does filter


def test_filter_needs_a_small_enough_step():
    with pytest.raises(ValueError, match="filter_cutoff"):
        sm.simulate_experiments(filter_cutoff=50.0, dt=1e-2)  # 2π 50 Hz × 10 ms = 3.1 > 2.5


@pytest.mark.parametrize("delay", [False, True])
def test_sampled_zoh_against_exact_discretisation(delay):
    """T_s = 20 ms (2 RK4 steps), ZOH, optionally one sample of delay: the exact recursion."""
    Ts = 2 * DT
    o = lin_run(sample_time=Ts, delay=delay)
    m = 2
    loop = Loop(L, 1000.0)
    n = int(round(T_CMP / Ts)) + 1
    for name in ("exp3_AB_H", "exp2_AB_H"):
        i = idx(o, name)
        wd_on = 0.0 if name.startswith("exp2") else 1.0
        dq0 = 1e-4 * np.ones(3) if name.startswith("exp2") else np.zeros(3)
        dq, u = loop.sampled(Ts, delay, n, dq0, T_SW[name], S_A, S_B, wd_on)
        # RK4 (10 ms) of the plant under a held command against its exact ZOH: the fast modes
        # (|λ dt| ≈ 0.55) that the step of w_d / Δq(0) excites leave ~1.5e-4 of the peak
        # (measured); a z_{k+1} in u_k instead of z_k would be off by ~T_s Ki e, ~1e-2
        np.testing.assert_allclose(o["q"][i, 0, :m * n:m] - Q0, dq, rtol=0, atol=5e-4 * np.abs(dq).max())
        np.testing.assert_allclose(o["tau_cmd"][i, 0, :m * n:m], u, rtol=0, atol=5e-4 * np.abs(u).max())
        # held between the samples
        tc = o["tau_cmd"][i, 0]
        np.testing.assert_array_equal(tc[1:m], np.broadcast_to(tc[0], (m - 1, 3)))
        # the loop rates: ln ρ / T_s of the one-step matrix built here
        for key, S in (("alpha_sampled", S_B), ("alpha_sampled_before", S_A)):
            rho = np.abs(np.linalg.eigvals(loop.sampled_matrix(Ts, delay, S))).max()
            assert o[key][i] == pytest.approx(np.log(rho) / Ts, rel=1e-6, abs=1e-9)
    if delay:
        assert np.all(o["tau_cmd"][:, 0, :m] == 0)  # u_{-1} = 0 on the first period


def test_sampling_off_is_the_default(out):
    """Explicit "off" values: the continuous results of the default call (its linear model;
    compiled separately, so to round-off rather than bit for bit)."""
    a = lin_run(sample_time=0.0, delay=False, filter_cutoff=None, scale=1.0, perturbation_at="start")
    n = len(a["time"])
    for name in ("exp1_A_P", "exp3_A_H"):
        for key in ("q", "tau_cmd", "w_e", "tau_meas"):  # the linear model of the default call
            ref = out[key][idx(out, name), 0, :n]
            np.testing.assert_allclose(a[key][idx(a, name), 0], ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert np.all(np.isnan(a["alpha_sampled"]))
    # the sampled loop is another loop (test_sampled_zoh_against_exact_discretisation)


def test_sampling_arguments_are_checked():
    with pytest.raises(ValueError, match="multiple of dt"):
        sm.simulate_experiments(dt=1e-3, sample_time=2.5e-3)
    with pytest.raises(ValueError, match="delay needs"):
        sm.simulate_experiments(delay=True)
    with pytest.raises(ValueError, match="scenario"):
        sm.simulate_experiments(scenarios=("exp4_AB_H",))
    with pytest.raises(ValueError, match="models"):
        sm.simulate_experiments(models=("quadratic",))


def test_perturbation_force_at_the_switch():
    """The kick of contact force f0 at the switch: A's phase stays exactly null."""
    o = lin_run(perturbation_force=0.05, perturbation_at="switch")
    i = idx(o, "exp2_AB_H")
    k = int(round(0.6 / DT))
    assert np.all(o["w_e"][i, 0, :k] == 0)
    assert np.linalg.norm(o["w_e"][i, 0, k, :3]) == pytest.approx(0.05, rel=1e-12)
    np.testing.assert_allclose(o["q"][i, 0, k] - Q0, Loop(L, 1000.0).kick(0.05), rtol=1e-12)


# ---- the live switch in both models (the default step and horizon: the compiled simulator)
SW_SCEN = ("exp1_A_P", "exp1_AB_P", "exp2_AB_H", "exp3_A_H", "exp3_AB_H")


@pytest.fixture(scope="module")
def switched():
    return sm.simulate_experiments(scenarios=SW_SCEN, switch_times={"exp3": 6.0})


def test_live_switch_keeps_z_and_starts_as_A(switched, out):
    o = switched
    a, ab = idx(o, "exp3_A_H"), idx(o, "exp3_AB_H")
    k = int(round(6.0 / 1e-2))
    assert o["switch_time"][ab] == pytest.approx(6.0) and o["switch_time"][a] == 0.0
    # before the switch: controller A's trace from t = 0, sample for sample (the state up to
    # t_switch included; the controller's outputs at t_switch are already B's)
    for key, upto in (("q", k + 1), ("qd", k + 1), ("z", k + 1), ("w_e", k + 1), ("w_d", k + 1),
                      ("tau_d", k), ("tau_meas", k), ("tau_c", k), ("tau_cmd", k)):
        np.testing.assert_array_equal(o[key][ab, :, :upto], o[key][a, :, :upto], err_msg=key)
        # and A's trace is the one of the default scenarios
        np.testing.assert_array_equal(o[key][a], out[key][idx(out, "exp3_A_H")], err_msg=key)
    # after it: B (S drops the moments) -- τ_meas jumps, z does not
    for m in (0, 1):
        z, tm = o["z"][ab, m], o["tau_meas"][ab, m]
        e_max = np.abs(o["tau_d"][ab, m] - tm)[k - 5:k + 5].max()
        assert np.abs(z[k + 1] - z[k]).max() <= 1e-2 * e_max * 1.01  # |Δz| <= dt max|e|
        typical = np.abs(np.diff(tm[k - 20:k], axis=0)).max()
        assert np.abs(tm[k] - tm[k - 1]).max() > 20 * typical, (np.abs(tm[k] - tm[k - 1]).max(), typical)
        assert np.abs(o["q"][ab, m, k + 50] - o["q"][a, m, k + 50]).max() > 1e-6
    # at P the switch changes nothing (S w_e = w_e): A -> B equals A throughout
    np.testing.assert_allclose(o["q"][idx(o, "exp1_AB_P")], o["q"][idx(o, "exp1_A_P")], rtol=0, atol=1e-13)
    loop = Loop(L, 1000.0)
    assert o["alpha"][ab] == pytest.approx(np.linalg.eigvals(loop.state_matrix(S_B)).real.max(), rel=1e-8)
    assert o["alpha_before"][ab] == pytest.approx(np.linalg.eigvals(loop.state_matrix(S_A)).real.max(), rel=1e-8)


def test_time_to_saturation_literal_protocol(switched):
    """Exp. 2 protocol in the literal reading (c = 1, k_t = 1000 N/m): Δq(0) = 1e-4, A for
    0.6 s, then B; the time from the switch to saturation against the linear unstable mode
    started from the simulated state at the switch."""
    o = switched
    i = idx(o, "exp2_AB_H")
    k = int(round(0.6 / 1e-2))
    loop = Loop(L, 1000.0)
    for m in (0, 1):
        x_sw = np.concatenate([o["q"][i, m, k] - Q0, o["qd"][i, m, k], o["z"][i, m, k]])
        est = modal_time(loop.state_matrix(S_B), loop.command_matrix(S_B), x_sw)
        assert 20.0 < est < 35.0
        assert o["time_to_saturation"][i, m] == pytest.approx(est, rel=0.01)
        assert o["saturation_time"][i, m] == pytest.approx(0.6 + o["time_to_saturation"][i, m])
    for name in ("exp1_AB_P", "exp3_A_H"):
        assert np.all(np.isnan(o["time_to_saturation"][idx(o, name)]))


def test_literal_saturation_time_against_the_mode(out):
    """exp2_B_H (B from t = 0, Δq(0) = 1e-4): the paper's Exp. 2 without the A phase."""
    i = idx(out, "exp2_B_H")
    loop = Loop(L, 1000.0)
    est = modal_time(loop.state_matrix(S_B), loop.command_matrix(S_B), np.r_[1e-4 * np.ones(3), np.zeros(6)])
    for m in (0, 1):
        assert out["time_to_saturation"][i, m] == pytest.approx(est, rel=0.01)


# ---- the saturation map
MAP_C = (1.0, 6.0, 8.0)
MAP_K = (1e3, 3.1622776601683795e4, 1e5)


@pytest.fixture(scope="module")
def maps():
    return [sm.saturation_map(MAP_C, MAP_K, sample_time=0.0, delay=False),
            sm.saturation_map(MAP_C, MAP_K, sample_time=1e-3, delay=True)]


def test_saturation_map(maps):
    """One test for the map's numbers (its simulator compiles once per test process):
    the time after the switch against the linear unstable mode (both sides of the horizon),
    monotone in c, and A's stability flag against numpy eigenvalues at P and H (continuous)
    and the spectral radius of the one-step matrix built here (1 ms ZOH + delay)."""
    cont, samp = maps
    f0, horizon = cont["params"]["perturbation_force"], cont["params"]["horizon"]
    assert cont["params"]["switch_time"] == pytest.approx(0.6)
    n_fin = n_never = 0
    for i, c in enumerate(MAP_C):
        for j, kt in enumerate(MAP_K):
            loop = Loop(L, kt, scale=c)
            est = modal_time(loop.state_matrix(S_B), loop.command_matrix(S_B), np.r_[loop.kick(f0), np.zeros(6)])
            t = cont["time"][i, j]
            if est > 1.2 * horizon:
                n_never += 1
                assert np.isnan(t), (c, kt)
            elif est < 0.8 * horizon:
                n_fin += 1
                assert t == pytest.approx(est, rel=0.01, abs=2 * sm.MAP_DT), (c, kt)
            loops = [Loop(0.0, kt, scale=c), loop]
            a = max(np.linalg.eigvals(lp.state_matrix(S_A)).real.max() for lp in loops)
            rho = max(np.abs(np.linalg.eigvals(lp.sampled_matrix(1e-3, True, S_A))).max() for lp in loops)
            assert bool(cont["a_stable"][i, j]) == (a < 0), (c, kt)
            assert bool(samp["a_stable"][i, j]) == (rho < 1), (c, kt)
            assert cont["rate_a_P"][i, j] == pytest.approx(
                np.linalg.eigvals(loops[0].state_matrix(S_A)).real.max(), rel=1e-8)
            assert cont["rate_b"][i, j] == pytest.approx(np.linalg.eigvals(loop.state_matrix(S_B)).real.max(),
                                                         rel=1e-8)
            fast = np.isfinite(t) and t <= 0.2 and a < 0
            assert bool(cont["fast"][i, j]) == fast
    assert n_fin >= 3 and n_never >= 3
    # c = 8, k_t = 1e5: ~160 ms, the paper's ~150 ms (footnote 4); c = 6: ~390 ms
    assert 0.1 < cont["time"][2, 2] < 0.2 < cont["time"][1, 2]
    assert not cont["saturated_before"].any() and not samp["saturated_before"].any()
    for m in maps:
        t = np.where(np.isfinite(m["time"]), m["time"], np.inf)
        assert np.all(t[1:] <= t[:-1])  # larger c: sooner (never later; inf: not within the horizon)
        assert np.all(np.diff(m["rate_b"], axis=0) > 0)
    # both sides of the thresholds on this grid
    assert cont["a_stable"].all() and samp["a_stable"].any() and not samp["a_stable"].all()
    assert cont["fast"].any() and not cont["fast"].all() and not samp["fast"].any()


@pytest.fixture(scope="module")
def fake_maps():
    """Two maps shaped as saturation_map returns them (the variables and the page are tested
    on these; no simulation)."""
    params = dict(switch_time=0.6, horizon=1.5, dt=2e-4, sample_time=0.0, delay=0.0, filter_cutoff=0.0,
                  tau_max=5.0, kp=0.6, ki=1.0, scale=float("nan"), b=50.0, perturbation_force=0.107,
                  model="linear", fast=0.2, q0=list(Q0))
    nan = np.nan
    t = np.array([[nan, nan, nan], [nan, 0.71, 0.39], [nan, 0.34, 0.16]])
    cont = dict(values=np.array(MAP_C), stiffnesses=np.array(MAP_K), vary="scale", time=t,
                saturated_before=np.zeros((3, 3), bool), a_stable=np.ones((3, 3), bool),
                fast=np.isfinite(t) & (np.nan_to_num(t, nan=9) <= 0.2),
                rate_b=np.array([[0.29, 0.36, 0.36], [1.6, 9.7, 18.1], [2.1, 18.8, 40.4]]),
                rate_a_P=-np.ones((3, 3)), rate_a_H=-np.ones((3, 3)), params=params)
    st = np.array([[True, True, False], [True, False, False], [True, False, False]])
    samp = dict(cont, time=np.array([[nan, nan, 0.62], [nan, 0.12, 0.04], [nan, 0.09, 0.03]]), a_stable=st,
                fast=np.zeros((3, 3), bool), rate_a_P=np.where(st, -1.0, 5.0), rate_a_H=np.where(st, -1.0, 5.0),
                params=dict(params, sample_time=1e-3, delay=1.0))
    return [cont, samp]


def _sat_file(maps, path):
    from kdm_sweep.io.result import Result
    from kdm_sweep.io.store import write_result

    c, v, a = sm.saturation_map_variables(maps)
    return write_result(Result(c, v, a), path, provenance={"kdm_sweep_version": "test", "name": "sat-test"})


def test_map_variables(fake_maps, tmp_path):
    from kdm_sweep.io.store import open_result, read_variable

    maps = fake_maps
    path = _sat_file(maps, tmp_path / "sat.h5")
    with open_result(path) as f:
        data, mask, dims = read_variable(f, "sat_map_time")
        assert dims == ("sat_sampling", "sat_scale", "sat_stiffness")
        assert f["sat_map_time"].attrs["units"] == "s" and "long_name" in f["sat_map_time"].attrs
        np.testing.assert_array_equal(mask, ~np.isfinite(np.stack([m["time"] for m in maps])))
        np.testing.assert_allclose(data[~mask], np.stack([m["time"] for m in maps])[~mask])
        st, _, _ = read_variable(f, "sat_map_a_stable")
        np.testing.assert_array_equal(st, np.stack([m["a_stable"] for m in maps]).astype(np.int8))
        assert list(f["sat_sampling"][()].astype(str)) == ["continuous", "ZOH 1 ms + 1-sample delay"]
        assert f.attrs["sim_sat_switch_time"] == pytest.approx(0.6)


def test_saturation_page_renders(fake_maps, tmp_path):
    import matplotlib as mpl
    from matplotlib.collections import LineCollection

    from kdm_sweep.atlas.layout import Doc, new_figure
    from kdm_sweep.atlas.pages import PAGES, saturation
    from kdm_sweep.atlas.reader import AtlasData
    from kdm_sweep.atlas.style import RC

    assert saturation.plan in PAGES
    path = _sat_file(fake_maps, tmp_path / "sat.h5")
    doc = Doc(AtlasData(path))
    saturation.plan(doc)
    assert [t for t, _ in doc.plans] == [saturation.TITLE]
    with mpl.rc_context(RC):
        fig = new_figure()
        doc.plans[0][1](fig, 1, 1)
    texts = " ".join(t.get_text() for t in fig.texts) + " " + " ".join(
        t.get_text() for ax in fig.axes for t in ax.texts)
    for word in ("continuous", "ZOH 1 ms", "ms", "> 1.5 s", "A unstable", "0.6 s"):
        assert word in texts + " ".join(ax.get_title() for ax in fig.axes), word
    # the ≤ 0.2 s & A-stable region is outlined in the continuous panel only
    outlines = [sum(isinstance(c, LineCollection) for c in ax.collections) for ax in fig.axes[:2]]
    assert outlines == [1, 0]
    # without the protocol's attributes (or the flags): no page
    import h5py

    with h5py.File(path, "a") as f:
        del f["sat_map_a_stable"]
    doc = Doc(AtlasData(path))
    saturation.plan(doc)
    assert doc.plans == []


@pytest.mark.slow
def test_map_nonlinear_and_ki_variants():
    """The nonlinear model gives the linear map's times (to a step or two); the map over k_i."""
    lin = sm.saturation_map(MAP_C, MAP_K, sample_time=0.0, delay=False)
    nl = sm.saturation_map(MAP_C, MAP_K, sample_time=0.0, delay=False, model="nonlinear")
    np.testing.assert_array_equal(np.isfinite(lin["time"]), np.isfinite(nl["time"]))
    ok = np.isfinite(lin["time"])
    np.testing.assert_allclose(nl["time"][ok], lin["time"][ok], atol=3 * sm.MAP_DT)
    ki = sm.saturation_map((1.0, 30.0), MAP_K, vary="ki", sample_time=0.0, delay=False)
    for i, k_i in enumerate((1.0, 30.0)):
        for j, kt in enumerate(MAP_K):
            loop = Loop(L, kt)
            loop.Ki = k_i * np.eye(3)
            est = modal_time(loop.state_matrix(S_B), loop.command_matrix(S_B),
                             np.r_[loop.kick(ki["params"]["perturbation_force"]), np.zeros(6)])
            if est < 1.2:
                assert ki["time"][i, j] == pytest.approx(est, rel=0.01, abs=4e-4)
            elif est > 1.8:
                assert np.isnan(ki["time"][i, j])
