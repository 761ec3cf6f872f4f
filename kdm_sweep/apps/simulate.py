"""Time-domain simulation of the paper's Experiments 1-3 (§VII-B, Figs. 12-16).

Setting (§VII): MC2E with θ3 frozen (n = 3: θ1, θ2, d4), ``J(q)`` at the tip P with
base axes, ``Kp = 0.6 I``, ``Ki = I``, ``B = 50 I``; the instrument is held by a
point clamp of stiffness ``k_t`` (rotational stiffness 0 by default) at the contact
coordinate ``c`` (tip P: ``c = 0``; handle H: ``c = L``). Controller A: ``S = I``
(27); controller B: ``S = diag(1, 1, 1, 0, 0, 0)`` (26).

Control law (19), (25)-(27), PI + feedforward on the joint torques::

    τ_d    = J^T S w_d,      τ_meas = J^T S w_m,
    τ_c    = sat(τ_d + c Kp (τ_d - τ_meas) + c Ki z),    ż = τ_d - τ_meas

``c`` (``scale``, default 1) is a common scale of the PI *output*: it multiplies the
proportional and the integral terms, not the feedforward ``τ_d`` and not the integral
state ``z`` (so the loop is the paper's with ``Kp -> c Kp``, ``Ki -> c Ki`` in the
feedback and the feedforward ``(I + c Kp) τ_d``). It stands for the units the paper's
gains are given in (a command in motor units, not N·m; the paper says nothing of
them): ``c = 1`` is the literal SI reading. ``w_m`` is the measured wrench: ``w_e``
itself, or ``w_e`` through the sensor filter (below).

``w_e`` is the wrench applied by the robot to the environment, at the expression
point P (SPEC §5): ``w_e = T(r)^T w_c``, ``r = p_c - p_P``, ``w_c`` the spring wrench
at the contact. ``sat`` clips each joint command to ``±tau_max`` (paper footnote 4;
N·m for θ1, θ2, N for d4); no anti-windup (the paper says nothing of one), so
the integral keeps growing while the command is saturated. Plant (6) (Coriolis
and gravity compensated by (5))::

    M(q) q̈ + B q̇ = τ_c - J^T w_e

Scenarios (labels ``exp<k>_<controller>_<clamp>``, :data:`SCENARIOS` by default):
controller ``A`` or ``B`` from t = 0, or ``AB``: **the live switch** of the paper,
controller A for ``t < t_switch`` and B from ``t_switch`` on, the PI integral ``z``
(and everything else) carried over; only ``S`` changes, in ``τ_d`` and ``τ_meas``.
``t_switch`` per experiment: :data:`SWITCH_TIMES` (§VII-B: Exp. 1 "at t ≈ 2.4 s"
(Fig. 12, w_d on, clamp at P), Exp. 2 "at t = 0.6 s" (Fig. 14, w_d = 0, clamp at H);
Figs. 12-14 plot the joint torques desired/measured and the forces/moments at P).
The switch falls on the step grid (``round(t_switch / dt)``; sampled: on the sample
grid): a step (RK4) or a sample period uses the controller of its start time, so
before the switch the trace is controller A's from t = 0, sample for sample.
:data:`PROTOCOL_SCENARIOS` are the paper's three runs with the switches.

Two models, both with the state ``x = [Δq; q̇; z; w_f]`` (``q = q0 + Δq``; ``z`` is the
PI integral; with ``τ_d = 0`` it is the ``z = -∫ τ_meas`` of SPEC §5; ``w_f`` the
sensor filter's state, frozen when the filter is off):

``linear``
    ``J = J(q0)``, ``M = M(q0)`` (paper (7), (8)), ``w_c = K_e J_c Δq`` with
    ``J_c = T(r0) J``, no saturation. With ``G_a = J_c^T K_e J_c`` and
    ``G_m = J^T S T^T K_e J_c`` (SPEC §5) the law above gives (``c = 1``, no filter)
    ``τ_meas = G_m Δq``, ``J^T w_e = G_a Δq`` and
    ``q̈ = M^-1 ((I + Kp) τ_d - Kp G_m Δq + Ki z - B q̇ - G_a Δq)``, i.e.::

        ẋ = A x + E τ_d(t),    E = [0; M^-1 (I + Kp); I]     (3n x n)
        τ_d(t) = J(q0)^T S w_d(t)

    with ``A`` = :func:`kdm_sweep.controllers.force.force_state_matrix` (SPEC §5): the
    feedforward ``τ_d`` enters the velocity rows through ``I + Kp`` (19) and the
    integral directly. :func:`linear_input_matrix` returns ``E``. With ``c``, replace
    ``Kp, Ki`` by ``c Kp, c Ki``.

``nonlinear``
    ``J(q)`` and ``M(q)`` (the robot's body-model inertia by default) evaluated
    along the motion; the spring anchored at the contact point's initial position:
    force ``k_t (p_c(q) - p_c(q0))``, moment ``k_r vee(R(q) R(q0)^T)`` (small-angle;
    0 for the default point clamp); ``r = p_c(q) - p_P(q)``; ``τ_c`` saturated.

Sampled-data control (``sample_time = T_s > 0``; default 0: continuous time, today's
law evaluated at every RK4 stage). The controller runs at ``t_k = k T_s``: it reads
``τ_meas(t_k)`` and ``τ_d(t_k)``, computes ``u_k = τ_d + c Kp e_k + c Ki z_k`` with
``e_k = τ_d(t_k) - τ_meas(t_k)`` and the forward-Euler integral
``z_{k+1} = z_k + T_s e_k``; the command applied on ``[t_k, t_k+1)`` (zero-order hold)
is ``u_k``, or ``u_{k-1}`` with ``delay`` (one sample of computation/communication
delay; ``u_{-1} = 0``); ``sat`` acts on the applied command. The plant is integrated by
RK4 with ``dt`` dividing ``T_s``. The linear sampled loop is then
``x_{k+1} = F x_k`` of :func:`sampled_closed_loop` (ZOH discretisation by ``expm``).

Sensor filter (``filter_cutoff = f_c`` Hz; default None: off, ``w_m = w_e``): a
first-order low-pass ``ẇ_f = 2π f_c (w_e - w_f)``, ``w_m = w_f``, ``w_f(0) = w_e(0)``,
on the **measured wrench** (the 6-axis sensor's signal, at P, before ``J^T(q) S``), not on
``τ_meas``: it stands for the sensor's/acquisition's anti-aliasing filter, which acts
on the sensor channels; ``J(q)`` is computed from the joint positions, which are not
filtered, and the selection ``S`` is software after the sensor, so that at the switch
``τ_meas`` changes at once (a filter on ``τ_meas`` would carry A's selection through its
memory). In the linear model the two are the same but for that. It is continuous
(analogue, before the sampler); its pole ``-2π f_c`` must be resolved by ``dt``:
``2π f_c dt <= 2.5`` (RK4's real stability limit is 2.78), else ``ValueError``.

Desired wrench (§VII-B): ``w_d = [f_x,d, f_y,d, f_z,d, 0, 0, 0]`` of triangular signals,
``f_y,d, f_z,d`` between 1 and 3 N and ``f_x,d`` between -1 and -3 N, all of period
``period`` (default 6 s), phase-shifted by a third of a period each (f_x starts at its
minimum magnitude 1 N, f_y a third of the way up, f_z two thirds), so the direction
of ``f_d`` varies; ``w_d`` switches on at t = 0 (a step from rest). The kinks of the
signals fall on multiples of ``period / 6`` (1 s by default), i.e. on step boundaries.
Experiment 2 uses ``w_d = 0`` and the initial perturbation ``Δq(0) = perturbation ·
(1, ..., 1)`` (rad for θ1, θ2, m for d4; default 1e-4) with the spring anchored at
``q0``, so that the unstable mode of B at H shows. With ``perturbation_force = f0`` (N)
the same direction is scaled so that the linearised spring force at the contact is
``||k_t (J_c Δq(0))_f|| = f0`` whatever ``k_t`` (for maps over ``k_t``: a sensor-noise
level rather than a displacement). :data:`DEFAULT_PERTURBATION_FORCE` is the force of
the default ``Δq(0)`` at H with k_t = 1000 N/m (≈ 0.107 N).

Integration: fixed-step classical RK4 with ``jax.lax.scan`` (the four stages as an
inner scan, so the right-hand side is compiled once; the sampler acts in stage 1),
default ``dt = 10 ms``: the fastest closed-loop pole at the paper's point
(k_t = 1000 N/m) is ≈ -55 s^-1, ``|λ dt| ≈ 0.55``, inside RK4's stability region
(2.78); against a tight-tolerance ``solve_ivp`` of the linear loop the traces agree to
~2e-5 of their peak (1/20 of that at 5 ms: fourth order), the error coming from the
fast modes the step of ``w_d`` at t = 0 excites. Stiff clamps need a smaller ``dt``:
the fast poles grow like ``sqrt(k_t (1 + c Kp) / M)`` (≈ 470 s^-1 at k_t = 1e5 N/m,
c = 8; ≈ 830 s^-1 at 3.16e5); :func:`saturation_map` uses ``dt = 0.2 ms``
(``|λ dt| <= 0.17``). Default ``duration`` 40 s: with k_t = 1000 N/m the divergence of
B at H is slow (α ≈ 0.29 s^-1; it grows only to ≈ 0.36 s^-1 for k_t -> ∞: it is set by
the PI integral, not by the spring) and the 1e-4 perturbation reaches the ±5
saturation after ≈ 28 s; 12 s of saturated motion follow. All scenarios × models run
in one ``jax.vmap``. Samples at ``t_k = k dt``, ``k = 0..N-1``,
``N = round(duration/dt) + 1``.

What the defaults show (k_t = 1000 N/m, q0 = (0.2, -0.1, 0.08)): at P a point clamp
exerts no moment at P, so ``S w_e = w_e`` and A and B give identical traces (Exp. 1);
θ1, θ2 then see only the joint stiffness ``k_t d4² = 6.4 N·m/rad`` and track τ_d
through a slow, lightly damped mode (-0.10 ± 0.34j s^-1): tens of % lag with a 6 s
period (d4 tracks to ~1 %); a stiffer clamp tracks better. At H (Exp. 3), A tracks to
~10 % and, by ``J^T w_d = J^T w_e`` on the spherical mechanism, the force at H is
``-d4 / (L - d4)`` times the desired one across the instrument and equal to it along
it, so only the transverse components are opposite (Fig. 16).

Why B at H is slow in the literal reading: across the instrument B measures
``g = -d4 / (L - d4)`` (≈ -0.296) times the torque A measures, so the transverse loop
has the integral gain ``Ki g < 0`` (positive feedback through the integral) and, for
``c Kp |g| < 1``, diverges at ``α∞ = c Ki |g| / (1 - c Kp |g|)`` for a rigid clamp
(0.36 s^-1 at c = 1). Past ``c Kp |g| = 1`` (``c > 5.6``) the proportional path itself
has a loop gain above one and the divergence is set by the mechanics (tens of s^-1 for
k_t ~ 1e5 N/m); :func:`saturation_map` maps the time from the switch to saturation over
``c`` (or ``k_i``) × ``k_t``.

Divergence figures, per scenario and model: ``switch_time`` (0 for a single controller),
``saturation_time`` = first sample at or after the switch where a joint command (the
unsaturated one, ``tau_cmd``) reaches ``tau_max`` (the linear model's command is tested
against the same threshold), ``time_to_saturation`` = ``saturation_time -
switch_time``; ``growth_rate`` = least-squares slope of ``log ||w_e||`` over the second
half of ``[switch_time, t_end]``, ``t_end`` the saturation time, else the end of the
trace; ``max_force`` = ``max_t ||f_e||`` (N). ``alpha`` (``alpha_before``) = spectral
abscissa of the linear continuous loop at ``q0`` with the controller after (before) the
switch, the filter included when on; sampled: ``alpha_sampled`` (``_before``) =
``ln ρ(F) / T_s``, the discrete loop's spectral radius as a rate (NaN in continuous time).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..controllers.force import force_state_matrix
from ..physics.environment import environment_matrix, spectral_abscissa
from ..physics.kinematics import twist_transform, vee
from ..robots import MC2E

SCENARIOS = ("exp1_A_P", "exp1_B_P", "exp2_A_H", "exp2_B_H", "exp3_A_H")
PROTOCOL_SCENARIOS = ("exp1_AB_P", "exp2_AB_H", "exp3_A_H")
SWITCH_TIMES = {"exp1": 2.4, "exp2": 0.6}  # s, §VII-B (Figs. 12 and 14)
MODELS = ("linear", "nonlinear")
SELECTIONS = {"A": (1.0, 1.0, 1.0, 1.0, 1.0, 1.0), "B": (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)}

DEFAULT_Q0 = (0.2, -0.1, 0.08)
DEFAULT_DT = 1e-2
DEFAULT_DURATION = 40.0
DEFAULT_PERIOD = 6.0
DEFAULT_TAU_MAX = 5.0
DEFAULT_PERTURBATION = 1e-4
DEFAULT_PERTURBATION_FORCE = 0.107  # N: ||f_c|| of Δq(0) = 1e-4 (1, 1, 1) at H, k_t = 1000 N/m (0.10701)

# saturation map (Exp. 2 protocol: A for 0.6 s, then B; clamp at H)
MAP_SCALES = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)
MAP_KI = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0)
MAP_STIFFNESSES = tuple(float(v) for v in np.logspace(3.0, 5.5, 6))  # 1e3 .. 3.16e5 N/m
MAP_HORIZON = 1.5  # s simulated after the switch
MAP_DT = 2e-4
MAP_SAMPLE_TIME = 1e-3  # s (1 kHz control) ...
MAP_DELAY = True  # ... with one sample of delay
MAP_FAST = 0.2  # s: "fast" saturation (the paper's ~150 ms, footnote 4)

_OMEGA_DT_MAX = 2.5  # 2π f_c dt limit (RK4's real-axis stability limit is 2.78)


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


# --------------------------------------------------------------------------- linear loop matrices
# NumPy/SciPy (small matrices, no compilation): the loop rates reported next to the traces
# and the stability flags of the saturation map.
def linear_plant(J, M, B, T, Ke, omega=None):
    """``(Ap, Bp, W)`` of the linear plant, ``xp = [Δq; q̇]``, or ``[Δq; q̇; w_f]`` with the
    sensor filter (``omega = 2π f_c`` rad/s)::

        Δq̇ = q̇,  M q̈ = u - B q̇ - G_a Δq,  ẇ_f = ω (W Δq - w_f),   w_e = W Δq

    ``W = T^T K_e T J`` (``G_a = J^T W``), ``u`` the applied joint command."""
    J, M, B, T, Ke = (np.asarray(a, float) for a in (J, M, B, T, Ke))
    n = J.shape[1]
    W = T.T @ Ke @ (T @ J)
    Minv = np.linalg.inv(M)
    Z, I = np.zeros((n, n)), np.eye(n)
    Ap = np.block([[Z, I], [-Minv @ (J.T @ W), -Minv @ B]])
    Bp = np.vstack([Z, Minv])
    if omega is not None:
        Ap = np.block([[Ap, np.zeros((2 * n, 6))], [omega * W, np.zeros((6, n)), -omega * np.eye(6)]])
        Bp = np.vstack([Bp, np.zeros((6, n))])
    return Ap, Bp, W


def measurement_matrix(J, S, W, filtered=False):
    """``C``: ``τ_meas = C xp = J^T S w_m``, ``w_m = w_f`` (``filtered``) or ``W Δq``."""
    J, S, W = (np.asarray(a, float) for a in (J, S, W))
    n = J.shape[1]
    JS = J.T @ S
    if filtered:
        return np.hstack([np.zeros((n, 2 * n)), JS])
    return np.hstack([JS @ W, np.zeros((n, n))])


def continuous_closed_loop(Ap, Bp, C, Kp, Ki):
    """``[[Ap - Bp Kp C, Bp Ki], [-C, 0]]`` on ``[xp; z]`` (``τ_d = 0``; ``Kp, Ki`` already × c).
    Without the filter it is :func:`kdm_sweep.controllers.force.force_state_matrix`."""
    n = C.shape[0]
    return np.block([[Ap - Bp @ Kp @ C, Bp @ Ki], [-C, np.zeros((n, n))]])


def zoh(Ap, Bp, Ts):
    """``(Φ, Γ)``: exact zero-order-hold discretisation, ``expm([[Ap, Bp], [0, 0]] Ts)``."""
    from scipy.linalg import expm

    m, n = Bp.shape
    E = expm(np.block([[Ap, Bp], [np.zeros((n, m + n))]]) * Ts)
    return E[:m, :m], E[:m, m:]


def sampled_closed_loop(Ap, Bp, C, Kp, Ki, Ts, delay=False):
    """``F`` of the sampled loop (``τ_d = 0``): ZOH plant (:func:`zoh`),
    ``u_k = -Kp C xp_k + Ki z_k``, ``z_{k+1} = z_k - Ts C xp_k``; state ``[xp; z]`` with the
    command ``u_k`` applied on ``[t_k, t_k+1)``, or ``[xp; z; u_{k-1}]`` with ``delay``."""
    Phi, Gam = zoh(Ap, Bp, Ts)
    n = Bp.shape[1]
    Zn, In = np.zeros((n, n)), np.eye(n)
    if not delay:
        return np.block([[Phi - Gam @ Kp @ C, Gam @ Ki], [-Ts * C, In]])
    return np.block([[Phi, np.zeros((Phi.shape[0], n)), Gam], [-Ts * C, In, Zn], [-Kp @ C, Ki, Zn]])


def _linearisation(robot, q0, c):
    J0 = robot.jacobian(q0, "tip", "base")
    M0 = robot.inertia(q0)
    pc0 = robot.contact_point(q0, c)
    r0 = pc0 - robot.expression_point(q0, "tip")
    return J0, M0, pc0, r0, twist_transform(r0)


def loop_rates(lin, Kp, Ki, B, S, Ke, sample_time=0.0, delay=False, filter_cutoff=None):
    """``(α, rate_sampled)`` of the linear loop: α = spectral abscissa of the continuous loop
    (the filter's states included when on), ``rate_sampled = ln ρ(F) / T_s`` of
    :func:`sampled_closed_loop` (NaN for ``T_s = 0``). ``lin = (J0, M0, T0)`` at the
    contact; ``Kp, Ki`` already multiplied by ``c``."""
    J0, M0, T0 = lin
    fc = 0.0 if filter_cutoff is None or not math.isfinite(float(filter_cutoff)) else float(filter_cutoff)
    omega = 2 * math.pi * fc if fc > 0 else None
    Ap, Bp, W = linear_plant(J0, M0, B, T0, Ke, omega)
    C = measurement_matrix(J0, S, W, omega is not None)
    Kp, Ki = np.asarray(Kp, float), np.asarray(Ki, float)
    alpha = float(np.linalg.eigvals(continuous_closed_loop(Ap, Bp, C, Kp, Ki)).real.max())
    Ts = float(sample_time or 0.0)
    if Ts <= 0:
        return alpha, float("nan")
    rho = float(np.abs(np.linalg.eigvals(sampled_closed_loop(Ap, Bp, C, Kp, Ki, Ts, delay))).max())
    return alpha, math.log(rho) / Ts if rho > 0 else -math.inf


# --------------------------------------------------------------------------- scenarios
def scenario_spec(name: str, instrument_length: float, switch_times=None):
    """``(S before, S after, t_switch, contact, w_d on, perturbed)`` of a label
    ``exp<k>_<A|B|AB>_<P|H>`` (``AB``: A, then B from ``switch_times[exp<k>]``)."""
    st = dict(SWITCH_TIMES, **(switch_times or {}))
    try:
        exp, ctrl, where = name.split("_")
        pre, post = (ctrl[0], ctrl[-1]) if ctrl in ("A", "B", "AB", "BA") else (None, None)
        c = {"P": 0.0, "H": float(instrument_length)}[where]
        if pre is None or not exp.startswith("exp"):
            raise KeyError(ctrl)
        t_sw = float(st[exp]) if pre != post else 0.0
    except (ValueError, KeyError) as e:
        raise ValueError(f"scenario {name!r}: expected exp<k>_<A|B|AB>_<P|H> with a switch time "
                         f"for exp<k> ({sorted(st)})") from e
    exp2 = exp == "exp2"
    return (SELECTIONS[pre], SELECTIONS[post], t_sw, c, 0.0 if exp2 else 1.0, 1.0 if exp2 else 0.0)


def scenario_table(instrument_length: float, scenarios=SCENARIOS):
    """Per scenario: (selection S diagonal after the switch, contact c, desired wrench on, perturbed)."""
    return [(s[1], s[3], s[4], s[5]) for s in (scenario_spec(n, instrument_length) for n in scenarios)]


# --------------------------------------------------------------------------- the simulator
def _make_one(robot, n_steps: int, linear_only: bool):
    """One run (traced numbers only; ``n_steps`` and ``linear_only`` static)."""
    n = robot.n

    def one(q0, gains, env, sim, scen, model):
        Kp, Ki, B, scale = gains
        k_t, k_r = env
        dt, period, pert, pert_is_force, m_sub, Ts, delay, f_c, pert_at = sim
        S_pre, S_post, k_sw, c, wd_on, perturbed = scen
        k_pert = pert_at * k_sw  # 0: Δq(0); the switch's step otherwise
        nonlinear, tau_max = model
        sampled = Ts > 0
        filtered = f_c > 0
        omega = 2.0 * jnp.pi * f_c
        Ke = environment_matrix(k_t, k_r)

        # linearisation at q0
        J0, M0, pc0, r0, T0 = _linearisation(robot, q0, c)
        Jc0 = T0 @ J0
        R0 = robot.tool_pose(q0)[1]

        def wrench(dq):
            """(J, M, w_e) of the model at Δq."""
            we_l = T0.T @ (Ke @ (Jc0 @ dq))
            if linear_only:
                return J0, M0, we_l
            q = q0 + dq
            # nonlinear kinematics / dynamics along the motion
            Jn = robot.jacobian(q, "tip", "base")
            Mn = robot.inertia(q)
            pc = robot.contact_point(q, c)
            rn = pc - robot.expression_point(q, "tip")
            Rn = robot.tool_pose(q)[1]
            wc_n = jnp.concatenate([k_t * (pc - pc0), k_r * vee(Rn @ R0.T)])
            we_n = twist_transform(rn).T @ wc_n
            nl = nonlinear > 0.5
            return jnp.where(nl, Jn, J0), jnp.where(nl, Mn, M0), jnp.where(nl, we_n, we_l)

        def terms(x, t, S, zd, uh, up, upd):
            dq, qd, z, wf = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
            J, M, w_e = wrench(dq)
            w_m = jnp.where(filtered, wf, w_e)
            w_d = wd_on * desired_wrench(t, period)
            tau_d = J.T @ (S @ w_d)
            tau_m = J.T @ (S @ w_m)
            err = tau_d - tau_m
            # the sampler (stage 1 of a step that starts on a sample): u_k from z_k, then z_{k+1}
            u_new = tau_d + scale * (Kp @ err) + scale * (Ki @ zd)
            zd2 = jnp.where(upd, zd + Ts * err, zd)
            uh2 = jnp.where(upd, jnp.where(delay > 0.5, up, u_new), uh)
            up2 = jnp.where(upd, u_new, up)
            tau_cont = tau_d + scale * (Kp @ err) + scale * (Ki @ z)
            tau_raw = jnp.where(sampled, uh2, tau_cont)
            tau_c = jnp.clip(tau_raw, -tau_max, tau_max)
            qdd = jnp.linalg.solve(M, tau_c - B @ qd - J.T @ w_e)
            xdot = jnp.concatenate([qd, qdd, jnp.where(sampled, jnp.zeros_like(err), err), omega * (w_e - wf)])
            rec = dict(tau_d=tau_d, tau_meas=tau_m, tau_c=tau_c, tau_cmd=tau_raw,
                       w_d=w_d, w_e=w_e, w_meas=w_m, q=q0 + dq, qd=qd, z=jnp.where(sampled, zd, z))
            return xdot, (zd2, uh2, up2), rec

        # classical RK4; the four stages run as an inner scan so that the (autodiff-heavy)
        # right-hand side is traced and compiled once, not four times
        rk_a = jnp.asarray([0.0, 0.5, 0.5, 1.0], q0.dtype)  # stage offsets
        rk_b = jnp.asarray([1.0, 2.0, 2.0, 1.0], q0.dtype) / 6.0  # weights
        rk_first = jnp.asarray([True, False, False, False])

        def step(carry, k):
            x, zd, uh, up = carry
            # the perturbation "at the switch": a jump of Δq at the start of step k_pert (> 0);
            # the filter's state does not jump (it lags the wrench)
            x = jnp.where((k_pert > 0) & (k == k_pert), x + jnp.concatenate([dq0, jnp.zeros(2 * n + 6, q0.dtype)]), x)
            t = k * dt
            S = jnp.where(k >= k_sw, S_post, S_pre)  # the controller of the step's start time
            on_sample = sampled & (jnp.mod(k, m_sub) == 0)

            def stage(carry, ab):
                k_prev, acc, zd, uh, up = carry
                a, w, first = ab
                k_i, (zd, uh, up), rec = terms(x + a * dt * k_prev, t + a * dt, S, zd, uh, up, on_sample & first)
                return (k_i, acc + w * k_i, zd, uh, up), rec

            (_, acc, zd, uh, up), recs = jax.lax.scan(
                stage, (jnp.zeros_like(x), jnp.zeros_like(x), zd, uh, up), (rk_a, rk_b, rk_first))
            # stage 1 is evaluated at (x, t): its outputs are the sample at t
            return (x + dt * acc, zd, uh, up), jax.tree_util.tree_map(lambda v: v[0], recs)

        ones = jnp.ones(n, q0.dtype)
        f_unit = jnp.linalg.norm(k_t * (Jc0[:3] @ ones))
        p_eff = jnp.where(pert_is_force > 0.5, pert / jnp.where(f_unit > 0, f_unit, 1.0), pert)
        dq0 = perturbed * p_eff * ones
        dq_start = jnp.where(k_pert > 0, 0.0, 1.0) * dq0
        x0 = jnp.concatenate([dq_start, jnp.zeros(2 * n, q0.dtype), wrench(dq_start)[2]])
        zn = jnp.zeros(n, q0.dtype)
        _, recs = jax.lax.scan(step, (x0, zn, zn, zn), jnp.arange(n_steps, dtype=q0.dtype))

        A = force_state_matrix(J0, M0, B, scale * Kp, scale * Ki, S_post, r0, Ke, jnp.zeros_like(Ke))
        alpha, _ = spectral_abscissa(A)
        return recs, (alpha, (J0, M0, T0))

    return one


def _make_core(robot, n_steps: int, linear_only: bool = False):
    """Jitted batch simulator (scenarios × models) for one robot and step count."""
    one = _make_one(robot, n_steps, linear_only)
    over_models = jax.vmap(one, in_axes=(None, None, None, None, None, 0))
    over_scen = jax.vmap(over_models, in_axes=(None, None, None, None, 0, None))
    return jax.jit(over_scen)


@functools.lru_cache(maxsize=8)
def _core_cached(robot, n_steps, linear_only):
    return _make_core(robot, n_steps, linear_only)


def _core(robot, n_steps, linear_only=False):
    try:
        hash(robot)
    except TypeError:  # e.g. a numpy inertia_constant: no caching
        return _make_core(robot, n_steps, linear_only)
    return _core_cached(robot, n_steps, linear_only)


def growth_rate(time, w_e, tau_cmd, tau_max, t_start=0.0):
    """Slope (1/s) of ``log ||w_e||`` over the second half of ``[t_start, t_end]``;
    ``t_end`` = first sample at or after ``t_start`` with ``|τ| >= tau_max``.

    Returns ``(rate, t_end, saturated)``.
    """
    i_start = int(np.searchsorted(time, t_start - 1e-9 * max(1.0, abs(t_start))))
    hit = np.nonzero(np.max(np.abs(tau_cmd[i_start:]), axis=-1) >= tau_max)[0]
    saturated = hit.size > 0
    i_end = i_start + int(hit[0]) if saturated else len(time) - 1
    i0 = i_start + (i_end - i_start) // 2
    if i_end - i0 < 2:
        return np.nan, float(time[i_end]), saturated
    norm = np.linalg.norm(w_e[i0:i_end + 1], axis=-1)
    tt = time[i0:i_end + 1]
    ok = norm > 0
    if ok.sum() < 2:
        return np.nan, float(time[i_end]), saturated
    slope = np.polyfit(tt[ok], np.log(norm[ok]), 1)[0]
    return float(slope), float(time[i_end]), saturated


def _sampling(dt, sample_time, delay, filter_cutoff):
    """Checked ``(m_sub, Ts, delay, f_c)``: ``T_s`` a multiple of ``dt``, the filter resolved."""
    dt = float(dt)
    Ts = float(sample_time or 0.0)
    if Ts < 0 or not math.isfinite(Ts):
        raise ValueError(f"sample_time must be >= 0 (0: continuous), got {sample_time!r}")
    m = 1
    if Ts > 0:
        m = int(round(Ts / dt))
        if m < 1 or abs(m * dt - Ts) > 1e-9 * Ts:
            raise ValueError(f"sample_time ({Ts:g} s) must be a whole multiple of dt ({dt:g} s)")
    d = int(delay)
    if d not in (0, 1):
        raise ValueError(f"delay: 0 or 1 sample, got {delay!r}")
    if d and Ts == 0:
        raise ValueError("delay needs sample_time > 0")
    fc = 0.0 if filter_cutoff is None or not math.isfinite(float(filter_cutoff)) else float(filter_cutoff)
    if fc < 0:
        raise ValueError(f"filter_cutoff must be > 0 Hz (None: off), got {filter_cutoff!r}")
    if fc > 0 and 2 * math.pi * fc * dt > _OMEGA_DT_MAX:
        raise ValueError(f"filter_cutoff {fc:g} Hz needs dt <= {_OMEGA_DT_MAX / (2 * math.pi * fc):.3g} s "
                         f"(RK4 stability), got dt = {dt:g} s")
    return m, Ts, d, fc


def _pert_at(where):
    if where not in ("start", "switch"):
        raise ValueError(f"perturbation_at: 'start' or 'switch', got {where!r}")
    return 1.0 if where == "switch" else 0.0


def _switch_step(t_sw, dt, m):
    """Step index of the switch: on the step grid, and on the sample grid when sampled."""
    return float(m * int(round(t_sw / (m * dt))))


def simulate_experiments(robot=None, q0=DEFAULT_Q0, duration=DEFAULT_DURATION, dt=DEFAULT_DT,
                         tau_max=DEFAULT_TAU_MAX, stiffness=1000.0, rotational_stiffness=0.0,
                         kp=0.6, ki=1.0, b=50.0, period=DEFAULT_PERIOD,
                         perturbation=DEFAULT_PERTURBATION, *, scale=1.0, sample_time=0.0, delay=False,
                         filter_cutoff=None, scenarios=SCENARIOS, switch_times=None,
                         perturbation_force=None, perturbation_at="start", models=MODELS) -> dict:
    """Simulate Experiments 1-3 of §VII-B, linear and nonlinear models (see module doc).

    ``robot``: default :func:`paper_robot` (body-model inertia). ``kp, ki, b``: scalars
    (``· I``) or n x n matrices. ``scale``: the PI-output scale ``c``. ``sample_time``
    (s; 0 = continuous), ``delay`` (one sample), ``filter_cutoff`` (Hz, None = off):
    sampled-data control and the sensor filter on the measured wrench. ``scenarios``:
    labels ``exp<k>_<A|B|AB>_<P|H>`` (:data:`SCENARIOS`, :data:`PROTOCOL_SCENARIOS`);
    ``switch_times`` overrides :data:`SWITCH_TIMES`. ``perturbation_force`` (N): Exp. 2's
    ``Δq(0)`` by its contact force instead of ``perturbation``. ``models``: a subset of
    :data:`MODELS` (``("linear",)`` skips the nonlinear model, much cheaper).
    The defaults reproduce the continuous-time results of before these options.
    Pure function of its arguments; returns numpy arrays:

    - ``time`` (T,), ``scenario`` (K,) labels, ``model`` (m,), ``joint_names`` (n,)
    - traces (K, m, T, n): ``tau_d``, ``tau_meas`` (from the measured, filtered wrench),
      ``tau_c`` (applied, saturated command; the linear model's is never saturated),
      ``tau_cmd`` (the command before ``sat``; sampled: the held one), ``q``, ``qd``, ``z``
      (the PI integral in use at ``t_k``); (K, m, T, 6): ``w_d``, ``w_e``, ``w_meas``
    - (K, m): ``growth_rate`` (1/s), ``max_force`` (N), ``saturation_time`` (s, NaN if
      the command never reaches ``tau_max`` after the switch), ``time_to_saturation`` (s);
      (K,): ``switch_time`` (s, 0 for one controller), ``alpha``, ``alpha_before``
      (spectral abscissae, 1/s), ``alpha_sampled``, ``alpha_sampled_before`` (``ln ρ / T_s``,
      NaN in continuous time), ``contact`` (m), ``selection`` ("A", "B" or "AB")
    - ``params``: the settings used (floats).
    """
    robot = paper_robot() if robot is None else robot
    n = robot.n
    n_steps = int(round(duration / dt)) + 1
    m_sub, Ts, d, fc = _sampling(dt, sample_time, delay, filter_cutoff)
    models = tuple(models)
    if not models or any(m not in MODELS for m in models) or len(set(models)) != len(models):
        raise ValueError(f"models: a subset of {MODELS}, got {models!r}")
    q0 = jnp.asarray(q0, dtype=jnp.float64)

    def mat(g):
        g = jnp.asarray(g, dtype=jnp.float64)
        return g * jnp.eye(n) if g.ndim == 0 else g

    gains = (mat(kp), mat(ki), mat(b), jnp.asarray(float(scale)))
    env = (jnp.asarray(float(stiffness)), jnp.asarray(float(rotational_stiffness)))
    pert_force = perturbation_force is not None
    sim = (jnp.asarray(float(dt)), jnp.asarray(float(period)),
           jnp.asarray(float(perturbation_force if pert_force else perturbation)),
           jnp.asarray(1.0 if pert_force else 0.0), jnp.asarray(float(m_sub)), jnp.asarray(Ts),
           jnp.asarray(float(d)), jnp.asarray(fc), jnp.asarray(_pert_at(perturbation_at)))
    L = float(getattr(robot, "instrument_length", 0.35))
    scenarios = tuple(scenarios)
    specs = [scenario_spec(s, L, switch_times) for s in scenarios]
    k_sw = [_switch_step(sp[2], dt, m_sub) for sp in specs]
    scen = (jnp.stack([jnp.diag(jnp.asarray(sp[0])) for sp in specs]),
            jnp.stack([jnp.diag(jnp.asarray(sp[1])) for sp in specs]),
            jnp.asarray(k_sw), jnp.asarray([sp[3] for sp in specs]),
            jnp.asarray([sp[4] for sp in specs]), jnp.asarray([sp[5] for sp in specs]))
    nl = [1.0 if m == "nonlinear" else 0.0 for m in models]
    model = (jnp.asarray(nl), jnp.asarray([float(tau_max) if v else jnp.inf for v in nl]))

    recs, (alpha, lin_all) = _core(robot, n_steps, models == ("linear",))(q0, gains, env, sim, scen, model)
    recs = {k: np.asarray(v) for k, v in recs.items()}
    time = np.arange(n_steps) * float(dt)
    t_switch = np.asarray(k_sw) * float(dt)

    K, Mo = len(scenarios), len(models)
    rate = np.full((K, Mo), np.nan)
    t_sat = np.full((K, Mo), np.nan)
    t_to = np.full((K, Mo), np.nan)
    for i in range(K):
        for m in range(Mo):
            g, t_end, sat = growth_rate(time, recs["w_e"][i, m], recs["tau_cmd"][i, m], tau_max, t_switch[i])
            rate[i, m] = g
            hit = np.nonzero(np.max(np.abs(recs["tau_cmd"][i, m]), axis=-1) >= tau_max)[0]
            if hit.size:
                t_sat[i, m] = time[hit[0]]
                if time[hit[0]] >= t_switch[i] - 1e-12:
                    t_to[i, m] = time[hit[0]] - t_switch[i]
    max_force = np.max(np.linalg.norm(recs["w_e"][..., :3], axis=-1), axis=-1)

    # loop rates (the same for both models: linearisation at q0); NumPy
    alpha = np.array(alpha)[:, 0]  # a writable copy
    Kp_c, Ki_c = float(scale) * np.asarray(gains[0]), float(scale) * np.asarray(gains[1])
    Bm, Ke = np.asarray(gains[2]), np.diag([float(stiffness)] * 3 + [float(rotational_stiffness)] * 3)
    alpha_b, rate_s, rate_sb = np.empty(K), np.full(K, np.nan), np.full(K, np.nan)
    for i, sp in enumerate(specs):
        lin = tuple(np.asarray(v)[i, 0] for v in lin_all)
        for j, S in ((0, sp[0]), (1, sp[1])):
            if j == 0 and sp[0] == sp[1]:
                continue
            if j == 1 and Ts == 0 and fc == 0:
                continue  # α from the simulator's force_state_matrix
            a, r = loop_rates(lin, Kp_c, Ki_c, Bm, np.diag(S), Ke, Ts, d, fc or None)
            if j == 1:
                rate_s[i] = r
                if fc > 0:
                    alpha[i] = a  # the filter's states included
            else:
                alpha_b[i], rate_sb[i] = a, r
        if sp[0] == sp[1]:
            alpha_b[i], rate_sb[i] = alpha[i], rate_s[i]

    out = dict(
        time=time,
        scenario=np.array(scenarios),
        model=np.array(models),
        joint_names=np.array(robot.active),
        contact=np.array([sp[3] for sp in specs]),
        selection=np.array([s.split("_")[1] for s in scenarios]),
        tau_d=recs["tau_d"], tau_meas=recs["tau_meas"], tau_c=recs["tau_c"], tau_cmd=recs["tau_cmd"],
        q=recs["q"], qd=recs["qd"], z=recs["z"],
        w_d=recs["w_d"], w_e=recs["w_e"], w_meas=recs["w_meas"],
        growth_rate=rate, max_force=max_force, saturation_time=t_sat,
        time_to_saturation=t_to, switch_time=t_switch,
        alpha=alpha, alpha_before=alpha_b, alpha_sampled=rate_s, alpha_sampled_before=rate_sb,
        params=dict(duration=float(duration), dt=float(dt), tau_max=float(tau_max),
                    stiffness=float(stiffness), rotational_stiffness=float(rotational_stiffness),
                    period=float(period), perturbation=float(perturbation),
                    perturbation_force=float(perturbation_force) if pert_force else float("nan"),
                    q0=np.asarray(q0).tolist(), scale=float(scale), sample_time=Ts, delay=float(d),
                    filter_cutoff=fc),
    )
    return out


# --------------------------------------------------------------------------- the saturation map
def _make_map(robot, n_steps: int, linear_only: bool, vary: str):
    """Jitted map over (c or k_i) × k_t of the Exp. 2 protocol (B at H after A): the time
    from the switch to saturation, and whether the command saturated before the switch."""
    one = _make_one(robot, n_steps, linear_only)

    def cell(q0, gains, env, sim, scen, model, tau_max):
        recs, _ = one(q0, gains, env, sim, scen, model)
        k_sw, dt = scen[2], sim[0]
        steps = jnp.arange(n_steps, dtype=q0.dtype)
        over = jnp.max(jnp.abs(recs["tau_cmd"]), axis=-1) >= tau_max
        hit = over & (steps >= k_sw)
        before = jnp.any(over & (steps < k_sw))
        t_sat = jnp.where(jnp.any(hit) & ~before, (jnp.argmax(hit) - k_sw) * dt, jnp.nan)
        return t_sat, before

    g_axes = (None, None, None, 0) if vary == "scale" else (None, 0, None, None)
    over_k = jax.vmap(cell, in_axes=(None, None, (0, None), None, None, None, None))
    over_g = jax.vmap(over_k, in_axes=(None, g_axes, None, None, None, None, None))

    def grid(q0, gains, env, sim, scen, model, tau_max):
        # the linearisations at H and at P (for the loop rates), once, not per cell
        lins = [_linearisation(robot, q0, c) for c in (scen[3], jnp.zeros_like(scen[3]))]
        return over_g(q0, gains, env, sim, scen, model, tau_max), [(J, M, T) for J, M, _, _, T in lins]

    return jax.jit(grid)


@functools.lru_cache(maxsize=4)
def _map_cached(robot, n_steps, linear_only, vary):
    return _make_map(robot, n_steps, linear_only, vary)


def saturation_map(values=None, stiffnesses=MAP_STIFFNESSES, *, vary="scale", robot=None, q0=DEFAULT_Q0,
                   switch_time=SWITCH_TIMES["exp2"], horizon=MAP_HORIZON, dt=MAP_DT,
                   sample_time=MAP_SAMPLE_TIME, delay=MAP_DELAY, filter_cutoff=None, tau_max=DEFAULT_TAU_MAX,
                   kp=0.6, ki=1.0, b=50.0, scale=1.0, perturbation_force=DEFAULT_PERTURBATION_FORCE,
                   perturbation_at="switch", model="linear", fast=MAP_FAST) -> dict:
    """Time from the switch A -> B to saturation, Exp. 2 protocol, over ``values × stiffnesses``.

    The run: clamp at H, ``w_d = 0``, controller A for ``t < switch_time``, then B (z carried
    over); a kick ``Δq = p (1, 1, 1)`` of contact force ``perturbation_force`` at the switch
    (``perturbation_at="start"``: at t = 0, decaying under A first); ``horizon`` s simulated
    after the switch, RK4 at ``dt`` (0.2 ms: stiff clamps); one ``jax.vmap`` over the grid. ``vary``: ``"scale"`` (``values`` = the PI-output scales
    ``c``, default :data:`MAP_SCALES`; ``ki`` fixed) or ``"ki"`` (``values`` = ``k_i``,
    default :data:`MAP_KI`; ``scale`` fixed). ``model``: ``"linear"`` (default: until the
    first saturation the command is the unsaturated one, and the motion up to it is small,
    a few mrad; the nonlinear map agrees to a step) or ``"nonlinear"`` (≈ 10× the cost). Sampling as in
    :func:`simulate_experiments` (default 1 ms ZOH with one sample of delay).

    Returns numpy arrays over (len(values), len(stiffnesses)): ``time`` (s after the
    switch; NaN where the command does not reach ``tau_max`` within ``horizon``, or reached it
    before the switch: ``saturated_before``),
    ``alpha_b`` (B at H, continuous spectral abscissa), ``rate_a_P``, ``rate_a_H`` (A's
    rate of the loop simulated: ``ln ρ / T_s`` of the sampled loop, the spectral abscissa
    in continuous time), ``alpha_a_P``, ``alpha_a_H`` (A, continuous), ``rate_b``
    (B, the simulated loop's), ``a_stable`` (A stable at P and at H: both ``rate_a`` < 0),
    ``fast`` (``time <= fast`` and ``a_stable``); and ``values``, ``stiffnesses``, ``vary``,
    ``params``.
    """
    if vary not in ("scale", "ki"):
        raise ValueError(f"vary: 'scale' or 'ki', got {vary!r}")
    if model not in MODELS:
        raise ValueError(f"model: one of {MODELS}, got {model!r}")
    values = np.asarray(MAP_SCALES if values is None and vary == "scale" else MAP_KI if values is None else values,
                        float)
    stiffnesses = np.asarray(stiffnesses, float)
    robot = paper_robot() if robot is None else robot
    n = robot.n
    m_sub, Ts, d, fc = _sampling(dt, sample_time, delay, filter_cutoff)
    k_sw = _switch_step(switch_time, dt, m_sub)
    n_steps = int(k_sw + round(horizon / dt)) + 1
    q0 = jnp.asarray(q0, dtype=jnp.float64)
    I = jnp.eye(n)
    if vary == "scale":
        gains = (kp * I, ki * I, b * I, jnp.asarray(values))
    else:
        gains = (kp * I, jnp.asarray(values)[:, None, None] * I, b * I, jnp.asarray(float(scale)))
    env = (jnp.asarray(stiffnesses), jnp.asarray(0.0))
    sim = (jnp.asarray(float(dt)), jnp.asarray(DEFAULT_PERIOD), jnp.asarray(float(perturbation_force)),
           jnp.asarray(1.0), jnp.asarray(float(m_sub)), jnp.asarray(Ts), jnp.asarray(float(d)), jnp.asarray(fc),
           jnp.asarray(_pert_at(perturbation_at)))
    L = float(getattr(robot, "instrument_length", 0.35))
    sp = scenario_spec("exp2_AB_H", L, {"exp2": switch_time})
    scen = (jnp.diag(jnp.asarray(sp[0])), jnp.diag(jnp.asarray(sp[1])), jnp.asarray(k_sw), jnp.asarray(sp[3]),
            jnp.asarray(sp[4]), jnp.asarray(sp[5]))
    nlv = 1.0 if model == "nonlinear" else 0.0
    mdl = (jnp.asarray(nlv), jnp.asarray(float(tau_max) if nlv else jnp.inf))
    try:
        hash(robot)
        fn = _map_cached(robot, n_steps, model == "linear", vary)
    except TypeError:
        fn = _make_map(robot, n_steps, model == "linear", vary)
    (t_sat, before), lins = fn(q0, gains, env, sim, scen, mdl, jnp.asarray(float(tau_max)))
    t_sat, before = np.asarray(t_sat), np.asarray(before)

    # loop rates (NumPy): B at H, A at H, A at P; continuous and, when sampled, ln ρ / T_s
    lin_H, lin_P = (tuple(np.asarray(v) for v in lin) for lin in lins)
    shape = (len(values), len(stiffnesses))
    rates = {k: np.full(shape, np.nan) for k in ("alpha_b", "alpha_a_H", "alpha_a_P", "rate_b", "rate_a_H",
                                                 "rate_a_P")}
    for i, v in enumerate(values):
        c_i, ki_i = (v, ki) if vary == "scale" else (scale, v)
        Kp_c, Ki_c = c_i * kp * np.eye(n), c_i * ki_i * np.eye(n)
        for j, k_t in enumerate(stiffnesses):
            Ke = np.diag([k_t] * 3 + [0.0] * 3)
            for key, lin, S in (("b", lin_H, sp[1]), ("a_H", lin_H, sp[0]), ("a_P", lin_P, sp[0])):
                a, r = loop_rates(lin, Kp_c, Ki_c, b * np.eye(n), np.diag(S), Ke, Ts, d, fc or None)
                rates["alpha_" + key][i, j] = a
                rates["rate_" + key][i, j] = r if Ts > 0 else a
    a_stable = (rates["rate_a_P"] < 0) & (rates["rate_a_H"] < 0)
    with np.errstate(invalid="ignore"):
        fast_ok = np.isfinite(t_sat) & (t_sat <= fast) & a_stable
    return dict(
        values=values, stiffnesses=stiffnesses, vary=vary,
        time=t_sat, saturated_before=before, a_stable=a_stable, fast=fast_ok, **rates,
        params=dict(switch_time=k_sw * float(dt), horizon=float(horizon), dt=float(dt), sample_time=Ts,
                    delay=float(d), filter_cutoff=fc, tau_max=float(tau_max), kp=float(kp),
                    ki=float(ki) if vary == "scale" else float("nan"),
                    scale=float(scale) if vary == "ki" else float("nan"), b=float(b),
                    perturbation_force=float(perturbation_force), model=model, fast=float(fast),
                    q0=np.asarray(q0).tolist()),
    )


def _sampling_label(p) -> str:
    if not p["sample_time"]:
        return "continuous"
    s = f"ZOH {1e3 * p['sample_time']:g} ms"
    if p["delay"]:
        s += " + 1-sample delay"
    if p["filter_cutoff"]:
        s += f" + {p['filter_cutoff']:g} Hz filter"
    return s


def saturation_map_variables(maps):
    """``(coords, variables, attrs)`` of a result file (:class:`kdm_sweep.io.result.Variable`)
    for :func:`saturation_map` outputs over the same grid, one per sampling setting
    (``sat_sampling``): ``sat_map_time`` (s, masked where the command does not reach
    ``tau_max`` within the horizon, or reached it before the switch), ``sat_map_a_stable``,
    ``sat_map_fast`` (flags), ``sat_map_rate_b``, ``sat_map_rate_a`` (1/s) over
    (``sat_sampling``, ``sat_scale`` or ``sat_ki``, ``sat_stiffness``); attrs ``sim_sat_*``."""
    from ..io.result import Variable as V

    m0 = maps[0]
    for m in maps[1:]:
        if m["vary"] != m0["vary"] or not (np.array_equal(m["values"], m0["values"])
                                           and np.array_equal(m["stiffnesses"], m0["stiffnesses"])):
            raise ValueError("saturation_map_variables: the maps must share their grid")
    gdim = "sat_scale" if m0["vary"] == "scale" else "sat_ki"
    glong = ("PI-output scale c (tau_c = tau_d + c Kp e + c Ki z)" if m0["vary"] == "scale"
             else "integral gain k_i (Ki = k_i I)")
    coords = {
        "sat_sampling": (np.array([_sampling_label(m["params"]) for m in maps], dtype=object),
                         {"kind": "label", "long_name": "controller sampling"}),
        gdim: (np.asarray(m0["values"], float), {"kind": "parameter", "units": "1", "long_name": glong}),
        "sat_stiffness": (np.asarray(m0["stiffnesses"], float),
                          {"kind": "parameter", "units": "N/m", "long_name": "clamp stiffness k_t"}),
    }
    d3 = ("sat_sampling", gdim, "sat_stiffness")
    stack = lambda key: np.stack([np.asarray(m[key]) for m in maps])  # noqa: E731
    t = stack("time")
    never = ~np.isfinite(t)
    flag = {"flag_values": np.array([0, 1], np.int8), "flag_meanings": "false true"}
    p = m0["params"]
    variables = {
        "sat_map_time": V(d3, np.where(never, 0.0, t),
                          {"units": "s", "long_name": "time from the switch A -> B to the first |tau_cmd| >= tau_max "
                                                      "(Exp. 2 protocol, clamp at H); masked: not within the horizon"},
                          never),
        "sat_map_a_stable": V(d3, stack("a_stable").astype(np.int8),
                              dict(flag, long_name="controller A stable at P and at H (continuous: spectral abscissa "
                                                   "< 0; sampled: spectral radius of the discrete loop < 1)")),
        "sat_map_fast": V(d3, stack("fast").astype(np.int8),
                          dict(flag, long_name=f"saturates within {p['fast']:g} s of the switch and A stable")),
        "sat_map_rate_b": V(d3, stack("rate_b"), {"units": "1/s", "long_name": "growth rate of B at H (continuous: "
                                                                               "spectral abscissa; sampled: ln(rho)/T_s)"}),
        "sat_map_rate_a": V(d3, np.maximum(stack("rate_a_P"), stack("rate_a_H")),
                            {"units": "1/s", "long_name": "growth rate of A, the larger of P and H"}),
    }
    attrs = {f"sim_sat_{k}": p[k] for k in ("switch_time", "horizon", "dt", "tau_max", "kp", "ki", "scale", "b",
                                            "perturbation_force", "fast", "model")}
    attrs["sim_sat_q0"] = np.asarray(p["q0"])
    return coords, variables, attrs
