"""Time-domain simulation of the paper's Experiments 1-3 (§VII-B, Figs. 12-16).

Setting (§VII): MC2E with θ3 frozen (n = 3: θ1, θ2, d4), ``J(q)`` at the tip P with
base axes, ``Kp = 0.6 I``, ``Ki = I``, ``B = 50 I``; the instrument is held by a
point clamp of stiffness ``k_t`` (rotational stiffness 0 by default) at the contact
coordinate ``c`` (tip P: ``c = 0``; handle H: ``c = L``). Controller A: ``S = I``
(27); controller B: ``S = diag(1, 1, 1, 0, 0, 0)`` (26).

Control law (19), (25)-(27), PI + feedforward on the joint torques::

    τ_d    = J^T S w_d,      τ_meas = J^T S w_e,
    τ_c    = sat(τ_d + Kp (τ_d - τ_meas) + Ki z),    ż = τ_d - τ_meas

``w_e`` is the wrench applied by the robot to the environment, at the expression
point P (SPEC §5): ``w_e = T(r)^T w_c``, ``r = p_c - p_P``, ``w_c`` the spring wrench
at the contact. ``sat`` clips each joint command to ``±tau_max`` (paper footnote 4;
N·m for θ1, θ2, N for d4); no anti-windup (the paper says nothing of one), so
the integral keeps growing while the command is saturated. Plant (6) (Coriolis
and gravity compensated by (5))::

    M(q) q̈ + B q̇ = τ_c - J^T w_e

Two models, both with the state ``x = [Δq; q̇; z]`` (``q = q0 + Δq``; ``z`` is the
PI integral; with ``τ_d = 0`` it is the ``z = -∫ τ_meas`` of SPEC §5):

``linear``
    ``J = J(q0)``, ``M = M(q0)`` (paper (7), (8)), ``w_c = K_e J_c Δq`` with
    ``J_c = T(r0) J``, no saturation. With ``G_a = J_c^T K_e J_c`` and
    ``G_m = J^T S T^T K_e J_c`` (SPEC §5) the law above gives
    ``τ_meas = G_m Δq``, ``J^T w_e = G_a Δq`` and
    ``q̈ = M^-1 ((I + Kp) τ_d - Kp G_m Δq + Ki z - B q̇ - G_a Δq)``, i.e.::

        ẋ = A x + E τ_d(t),    E = [0; M^-1 (I + Kp); I]     (3n x n)
        τ_d(t) = J(q0)^T S w_d(t)

    with ``A`` = :func:`kdm_sweep.controllers.force.force_state_matrix` (SPEC §5): the
    feedforward ``τ_d`` enters the velocity rows through ``I + Kp`` (19) and the
    integral directly. :func:`linear_input_matrix` returns ``E``.

``nonlinear``
    ``J(q)`` and ``M(q)`` (the robot's body-model inertia by default) evaluated
    along the motion; the spring anchored at the contact point's initial position:
    force ``k_t (p_c(q) - p_c(q0))``, moment ``k_r vee(R(q) R(q0)^T)`` (small-angle;
    0 for the default point clamp); ``r = p_c(q) - p_P(q)``; ``τ_c`` saturated.

Desired wrench (§VII-B): ``w_d = [f_x,d, f_y,d, f_z,d, 0, 0, 0]`` of triangular signals,
``f_y,d, f_z,d`` between 1 and 3 N and ``f_x,d`` between -1 and -3 N, all of period
``period`` (default 6 s), phase-shifted by a third of a period each (f_x starts at its
minimum magnitude 1 N, f_y a third of the way up, f_z two thirds), so the direction
of ``f_d`` varies; ``w_d`` switches on at t = 0 (a step from rest). The kinks of the
signals fall on multiples of ``period / 6`` (1 s by default), i.e. on step boundaries.
Experiment 2 uses ``w_d = 0`` and the initial perturbation ``Δq(0) = perturbation ·
(1, ..., 1)`` (rad for θ1, θ2, m for d4; default 1e-4) with the spring anchored at
``q0``, so that the unstable mode of B at H shows.

Integration: fixed-step classical RK4 with ``jax.lax.scan`` (the four stages as an
inner scan, so the right-hand side is compiled once), default ``dt = 10 ms``: the
fastest closed-loop pole at the paper's point (k_t = 1000 N/m) is ≈ -55 s^-1,
``|λ dt| ≈ 0.55``, inside RK4's stability region (2.78); against a tight-tolerance
``solve_ivp`` of the linear loop the traces agree to ~2e-5 of their peak (1/20 of that
at 5 ms: fourth order), the error coming from the fast modes the step of ``w_d`` at
t = 0 excites. For much stiffer clamps (fast poles ~ sqrt(k_t/M)) pass a smaller
``dt``. Default ``duration`` 40 s: with k_t = 1000 N/m the divergence of B at H is
slow (α ≈ 0.29 s^-1; it grows only to ≈ 0.36 s^-1 for k_t -> ∞: it is set by the PI
integral, not by the spring) and the 1e-4 perturbation reaches the ±5 saturation
after ≈ 28 s; 12 s of saturated motion follow. All scenarios × models run in one
``jax.vmap``. Samples at ``t_k = k dt``, ``k = 0..N-1``, ``N = round(duration/dt) + 1``.

What the defaults show (k_t = 1000 N/m, q0 = (0.2, -0.1, 0.08)): at P a point clamp
exerts no moment at P, so ``S w_e = w_e`` and A and B give identical traces (Exp. 1);
θ1, θ2 then see only the joint stiffness ``k_t d4² = 6.4 N·m/rad`` and track τ_d
through a slow, lightly damped mode (-0.10 ± 0.34j s^-1): tens of % lag with a 6 s
period (d4 tracks to ~1 %); a stiffer clamp tracks better. At H (Exp. 3), A tracks to
~10 % and, by ``J^T w_d = J^T w_e`` on the spherical mechanism, the force at H is
``-d4 / (L - d4)`` times the desired one across the instrument and equal to it along
it, so only the transverse components are opposite (Fig. 16).

Divergence figures, per scenario and model: ``growth_rate`` = least-squares slope of
``log ||w_e||`` over ``[t_end / 2, t_end]``, ``t_end`` the first sample where a joint
command reaches ``tau_max`` (the linear model's unsaturated command is tested against
the same threshold), else the end of the trace; ``max_force`` = ``max_t ||f_e||``
(N). ``alpha`` = spectral abscissa of the linear loop at ``q0`` per scenario.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..controllers.force import force_state_matrix
from ..physics.environment import environment_matrix, spectral_abscissa
from ..physics.kinematics import twist_transform, vee
from ..robots import MC2E

SCENARIOS = ("exp1_A_P", "exp1_B_P", "exp2_A_H", "exp2_B_H", "exp3_A_H")
MODELS = ("linear", "nonlinear")
SELECTIONS = {"A": (1.0, 1.0, 1.0, 1.0, 1.0, 1.0), "B": (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)}

DEFAULT_Q0 = (0.2, -0.1, 0.08)
DEFAULT_DT = 1e-2
DEFAULT_DURATION = 40.0
DEFAULT_PERIOD = 6.0
DEFAULT_TAU_MAX = 5.0
DEFAULT_PERTURBATION = 1e-4


def paper_robot(instrument_length: float = 0.35) -> MC2E:
    """MC2E with θ3 frozen at 0 (the paper's n = 3 joints θ1, θ2, d4)."""
    return MC2E(active=("theta1", "theta2", "d4"), frozen=(("theta3", 0.0),),
                instrument_length=instrument_length)


def triangle(t, period, phase=0.0):
    """Unit triangle wave in [0, 1], 0 at ``t/period + phase`` integer, 1 half a period later."""
    u = t / period + phase
    return 1.0 - jnp.abs(2.0 * (u - jnp.floor(u)) - 1.0)


def desired_wrench(t, period=DEFAULT_PERIOD):
    """``w_d(t)`` of §VII-B: ``f_x,d ∈ [-3, -1]``, ``f_y,d, f_z,d ∈ [1, 3]`` N, zero moments."""
    mag = 1.0 + 2.0 * jnp.stack([triangle(t, period, p) for p in (0.0, 1.0 / 3.0, 2.0 / 3.0)])
    f = mag * jnp.asarray([-1.0, 1.0, 1.0], dtype=mag.dtype)
    return jnp.concatenate([f, jnp.zeros(3, dtype=f.dtype)])


def linear_input_matrix(M, Kp):
    """``E = [0; M^-1 (I + Kp); I]``: ``ẋ = A x + E τ_d`` for the linear loop (see module doc)."""
    n = M.shape[0]
    return jnp.concatenate(
        [jnp.zeros((n, n), M.dtype), jnp.linalg.solve(M, jnp.eye(n, dtype=M.dtype) + Kp),
         jnp.eye(n, dtype=M.dtype)], axis=0)


def scenario_table(instrument_length: float):
    """Per scenario: (selection S diagonal, contact c, desired wrench on, perturbed)."""
    out = []
    for name in SCENARIOS:
        exp, ctrl, where = name.split("_")
        c = 0.0 if where == "P" else float(instrument_length)
        exp2 = exp == "exp2"
        out.append((SELECTIONS[ctrl], c, 0.0 if exp2 else 1.0, 1.0 if exp2 else 0.0))
    return out


def _make_core(robot, n_steps: int):
    """Jitted batch simulator for one robot and step count (traced numbers elsewhere)."""
    n = robot.n

    def one(q0, gains, env, sim, scen, model):
        Kp, Ki, B = gains
        k_t, k_r = env
        dt, period, pert = sim
        S, c, wd_on, perturbed = scen
        nonlinear, tau_max = model
        Ke = environment_matrix(k_t, k_r)

        # linearisation at q0
        J0 = robot.jacobian(q0, "tip", "base")
        M0 = robot.inertia(q0)
        pc0 = robot.contact_point(q0, c)
        r0 = pc0 - robot.expression_point(q0, "tip")
        T0 = twist_transform(r0)
        Jc0 = T0 @ J0
        R0 = robot.tool_pose(q0)[1]

        def terms(x, t):
            dq, qd, z = x[:n], x[n:2 * n], x[2 * n:]
            q = q0 + dq
            # nonlinear kinematics / dynamics along the motion
            Jn = robot.jacobian(q, "tip", "base")
            Mn = robot.inertia(q)
            pc = robot.contact_point(q, c)
            rn = pc - robot.expression_point(q, "tip")
            Rn = robot.tool_pose(q)[1]
            wc_n = jnp.concatenate([k_t * (pc - pc0), k_r * vee(Rn @ R0.T)])
            we_n = twist_transform(rn).T @ wc_n
            we_l = T0.T @ (Ke @ (Jc0 @ dq))
            nl = nonlinear > 0.5
            J = jnp.where(nl, Jn, J0)
            M = jnp.where(nl, Mn, M0)
            w_e = jnp.where(nl, we_n, we_l)
            w_d = wd_on * desired_wrench(t, period)
            tau_d = J.T @ (S @ w_d)
            tau_m = J.T @ (S @ w_e)
            err = tau_d - tau_m
            tau_raw = tau_d + Kp @ err + Ki @ z
            tau_c = jnp.clip(tau_raw, -tau_max, tau_max)
            qdd = jnp.linalg.solve(M, tau_c - B @ qd - J.T @ w_e)
            xdot = jnp.concatenate([qd, qdd, err])
            rec = dict(tau_d=tau_d, tau_meas=tau_m, tau_c=tau_c, tau_cmd=tau_raw,
                       w_d=w_d, w_e=w_e, q=q)
            return xdot, rec

        # classical RK4; the four stages run as an inner scan so that the (autodiff-heavy)
        # right-hand side is traced and compiled once, not four times
        rk_a = jnp.asarray([0.0, 0.5, 0.5, 1.0], q0.dtype)  # stage offsets
        rk_b = jnp.asarray([1.0, 2.0, 2.0, 1.0], q0.dtype) / 6.0  # weights

        def step(x, k):
            t = k * dt

            def stage(carry, ab):
                k_prev, acc = carry
                a, w = ab
                k_i, rec = terms(x + a * dt * k_prev, t + a * dt)
                return (k_i, acc + w * k_i), rec

            (_, acc), recs = jax.lax.scan(stage, (jnp.zeros_like(x), jnp.zeros_like(x)), (rk_a, rk_b))
            # stage 1 is evaluated at (x, t): its outputs are the sample at t
            return x + dt * acc, jax.tree_util.tree_map(lambda v: v[0], recs)

        x0 = jnp.concatenate([perturbed * pert * jnp.ones(n, q0.dtype), jnp.zeros(2 * n, q0.dtype)])
        _, recs = jax.lax.scan(step, x0, jnp.arange(n_steps, dtype=q0.dtype))

        A = force_state_matrix(J0, M0, B, Kp, Ki, S, r0, Ke, jnp.zeros_like(Ke))
        alpha, _ = spectral_abscissa(A)
        return recs, alpha

    over_models = jax.vmap(one, in_axes=(None, None, None, None, None, 0))
    over_scen = jax.vmap(over_models, in_axes=(None, None, None, None, 0, None))
    return jax.jit(over_scen)


@functools.lru_cache(maxsize=8)
def _core_cached(robot, n_steps):
    return _make_core(robot, n_steps)


def _core(robot, n_steps):
    try:
        hash(robot)
    except TypeError:  # e.g. a numpy inertia_constant: no caching
        return _make_core(robot, n_steps)
    return _core_cached(robot, n_steps)


def growth_rate(time, w_e, tau_cmd, tau_max):
    """Slope (1/s) of ``log ||w_e||`` over ``[t_end/2, t_end]``; ``t_end`` = first ``|τ| >= tau_max``.

    Returns ``(rate, t_end, saturated)``.
    """
    hit = np.nonzero(np.max(np.abs(tau_cmd), axis=-1) >= tau_max)[0]
    saturated = hit.size > 0
    i_end = int(hit[0]) if saturated else len(time) - 1
    i0 = i_end // 2
    if i_end - i0 < 2:
        return np.nan, float(time[i_end]), saturated
    norm = np.linalg.norm(w_e[i0:i_end + 1], axis=-1)
    tt = time[i0:i_end + 1]
    ok = norm > 0
    if ok.sum() < 2:
        return np.nan, float(time[i_end]), saturated
    slope = np.polyfit(tt[ok], np.log(norm[ok]), 1)[0]
    return float(slope), float(time[i_end]), saturated


def simulate_experiments(robot=None, q0=DEFAULT_Q0, duration=DEFAULT_DURATION, dt=DEFAULT_DT,
                         tau_max=DEFAULT_TAU_MAX, stiffness=1000.0, rotational_stiffness=0.0,
                         kp=0.6, ki=1.0, b=50.0, period=DEFAULT_PERIOD,
                         perturbation=DEFAULT_PERTURBATION) -> dict:
    """Simulate Experiments 1-3 of §VII-B, linear and nonlinear models (see module doc).

    ``robot``: default :func:`paper_robot` (body-model inertia). ``kp, ki, b``: scalars
    (``· I``) or n x n matrices. Pure function of its arguments; returns numpy arrays:

    - ``time`` (T,), ``scenario`` (K,) labels :data:`SCENARIOS`, ``model`` (2,) :data:`MODELS`,
      ``joint_names`` (n,)
    - traces (K, 2, T, n): ``tau_d``, ``tau_meas``, ``tau_c`` (applied, saturated command;
      the linear model's is never saturated), ``q``; (K, 2, T, 6): ``w_d``, ``w_e``
    - (K, 2): ``growth_rate`` (1/s), ``max_force`` (N), ``saturation_time`` (s, NaN if
      the command never reaches ``tau_max``); (K,): ``alpha`` (spectral abscissa, 1/s),
      ``contact`` (m), ``selection`` ("A"/"B")
    - ``params``: the settings used (floats).
    """
    robot = paper_robot() if robot is None else robot
    n = robot.n
    n_steps = int(round(duration / dt)) + 1
    q0 = jnp.asarray(q0, dtype=jnp.float64)

    def mat(g):
        g = jnp.asarray(g, dtype=jnp.float64)
        return g * jnp.eye(n) if g.ndim == 0 else g

    gains = (mat(kp), mat(ki), mat(b))
    env = (jnp.asarray(float(stiffness)), jnp.asarray(float(rotational_stiffness)))
    sim = (jnp.asarray(float(dt)), jnp.asarray(float(period)), jnp.asarray(float(perturbation)))
    L = float(getattr(robot, "instrument_length", 0.35))
    table = scenario_table(L)
    scen = (jnp.stack([jnp.diag(jnp.asarray(s)) for s, *_ in table]),
            jnp.asarray([t[1] for t in table]), jnp.asarray([t[2] for t in table]),
            jnp.asarray([t[3] for t in table]))
    model = (jnp.asarray([0.0, 1.0]), jnp.asarray([jnp.inf, float(tau_max)]))

    recs, alpha = _core(robot, n_steps)(q0, gains, env, sim, scen, model)
    recs = {k: np.asarray(v) for k, v in recs.items()}
    time = np.arange(n_steps) * float(dt)

    K = len(SCENARIOS)
    rate = np.full((K, 2), np.nan)
    t_sat = np.full((K, 2), np.nan)
    for i in range(K):
        for m in range(2):
            g, t_end, sat = growth_rate(time, recs["w_e"][i, m], recs["tau_cmd"][i, m], tau_max)
            rate[i, m] = g
            if sat:
                t_sat[i, m] = t_end
    max_force = np.max(np.linalg.norm(recs["w_e"][..., :3], axis=-1), axis=-1)

    out = dict(
        time=time,
        scenario=np.array(SCENARIOS),
        model=np.array(MODELS),
        joint_names=np.array(robot.active),
        contact=np.array([t[1] for t in table]),
        selection=np.array([s.split("_")[1] for s in SCENARIOS]),
        tau_d=recs["tau_d"], tau_meas=recs["tau_meas"], tau_c=recs["tau_c"], q=recs["q"],
        w_d=recs["w_d"], w_e=recs["w_e"],
        growth_rate=rate, max_force=max_force, saturation_time=t_sat,
        alpha=np.asarray(alpha)[:, 0],  # the same for both models (linearisation at q0)
        params=dict(duration=float(duration), dt=float(dt), tau_max=float(tau_max),
                    stiffness=float(stiffness), rotational_stiffness=float(rotational_stiffness),
                    period=float(period), perturbation=float(perturbation),
                    q0=np.asarray(q0).tolist()),
    )
    return out
