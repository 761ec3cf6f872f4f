"""The stages of a sweep, declared: what each computes, over which axes, and what it writes.

Each quantity is computed only over the axes it depends on (SPEC §8):

==========================  ==============================================
configuration               J, M, expression point, contact offsets r, rank J
configuration × selection   assumption1, c1_holds, c1_residual
configuration × gains       prop2_analytic, prop2_numeric, prop2_margin; the kind's own
                            (damping_velocity with (50): prop5_exact, prop5_margin)
conf × gains × selection    passivity_index_grid, passivity_omega_grid, passive_grid (the ω grid)
conf × gains × selection    passivity_index, passivity_omega, passive, passive_certified (exact)
 … × contact × stiffness    spectral_abscissa, stability_class (certified fast path, eig fallback)
==========================  ==============================================

A :class:`Stage` carries its axis groups, its per-point kernel (and the fallback of a
certified fast path), the earlier stage whose per-point outputs its kernel also reads
(``prior``: the exact passivity test starts from the grid verdict), whether it compiles without LAPACK (then it is sharded over the
host devices and runs ``chunk_factor`` times larger chunks), and the
:class:`VariableSpec` of every variable it writes. The result and the size estimate are
both built from these declarations (:mod:`kdm_sweep.engine.plan`).

Axis groups: ``q`` (the configuration grid), ``config`` (the kinematics stage's
outputs over it, a :class:`Kinematics`), ``gains`` (kp, ki, b), ``selection``,
``contact`` (indices into the contact offsets of ``config``) and ``stiffness``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..controllers.base import Point
from ..controllers.joint_torque import joint_torque_passivity, joint_torque_passivity_fast
from ..io.result import BOOL_ATTRS
from ..physics import conditions as cond
from ..physics import environment as env
from ..physics import exact_passivity as exact

__all__ = ["Stage", "VariableSpec", "Kinematics", "GROUP_DIMS", "kinematics", "conditions", "prop2",
           "kind_conditions", "passivity", "passivity_zeros", "passivity_exact", "closed_loop", "gain_matrices", "point"]

# Chunk length of a LAPACK-free stage, in units of run.chunk_size (the SAFE_CHUNK limit is
# about batched LAPACK). Measured on W1/W2 (2 host devices): 16,384 force closed-loop
# systems per chunk, whole chunks for the cheap per-point stages; passivity and closed-loop
# chunks hold several calls, dispatched ahead of the host's work.
CHUNK_FACTOR = {"kinematics": 8, "conditions": 32, "prop2": 8, "passivity": 4, "closed_loop": 32}
# Points per call of a LAPACK-free stage without an ω axis (else one call per chunk). The
# closed loop skips the points where Assumption 1 fails, and a chunk's last call is
# padded: 2,048-point calls waste less of the chunk than one 16,384-point call (measured
# on 16x W2, 24 % undefined: 2.64 s against 2.95 s warm; W3, none undefined: the same).
CALL_POINTS = {"closed_loop": 2048}
# A gated stage (the exact verdict: only where the grid says passive, ~6 % of W1's
# points) runs chunks this many times longer, in calls of GATED_CALL points, so that its
# calls are full and few (GATED_CALL <= SAFE_CHUNK: it may have LAPACK calls, then one at a time).
GATED_FACTOR, GATED_CALL = 8, 64


@dataclass(frozen=True)
class VariableSpec:
    """A stored variable: output ``output`` of its stage's kernel, over the stage's axes.

    ``dtype``: stored type. ``masked``: stored as ``_FillValue`` where Assumption 1
    fails; ``undefined_code``: that value is stored there instead (no fill).
    """

    name: str
    output: int
    dtype: str = "f8"
    attrs: dict = field(default_factory=dict, compare=False)
    masked: bool = False
    undefined_code: int | None = None

    @property
    def itemsize(self) -> int:
        return np.dtype(self.dtype).itemsize


@dataclass(frozen=True)
class Stage:
    """One stage of a sweep (module docstring). ``lanes``: (point, ω) lanes per point;
    a call's point count is then sized to keep about ``LANES_PER_DEVICE`` lanes per
    device. ``defined_only``: computed only where Assumption 1 holds (needs the
    ``config`` and ``selection`` axes)."""

    name: str
    axes: tuple[str, ...]
    kernel: Callable = field(compare=False)
    variables: tuple[VariableSpec, ...] = ()
    fallback: Callable | None = field(default=None, compare=False)
    lapack_free: bool = False
    lanes: int | None = None
    defined_only: bool = False
    prior: tuple[str, ...] | None = None  # its kernel's last argument: those stages' outputs at the point
    gate: int | None = None  # computed only where that output of ``prior`` is nonzero ...
    skipped: Callable | None = field(default=None, compare=False)  # ... elsewhere: skipped(prior outputs)
    host: Callable | None = field(default=None, compare=False)  # NumPy step on the computed points' outputs

    @property
    def chunk_factor(self) -> int:
        if self.gate is not None:
            return GATED_FACTOR
        return CHUNK_FACTOR.get(self.name, 1) if self.lapack_free else 1


class Kinematics(NamedTuple):
    """The kinematics stage's outputs at one configuration (SPEC §1, §5)."""

    J: jax.Array  # 6 x n at the expression point, in the sweep's frame
    M: jax.Array  # n x n, symmetrised
    r: jax.Array  # (contacts, 3): contact point - expression point, in the Jacobian's axes
    sigma_max_M: jax.Array
    rank_full: jax.Array  # rank J = n


GROUP_DIMS = {"gains": ("kp", "ki", "b"), "selection": ("selection",), "contact": ("contact",),
              "stiffness": ("stiffness",)}  # q and config: the joint axes


def gain_matrices(g, n):
    """``(Kp, Ki, B) = (kp I, ki I, b I)`` from a grid point ``g = (kp, ki, b)``."""
    eye = jnp.eye(n)
    return g[0] * eye, g[1] * eye, g[2] * eye


def point(J, M, g, S) -> Point:
    """The controller's :class:`Point` at a configuration, gain point ``g`` and selection ``S``."""
    return Point(J, M, *gain_matrices(g, M.shape[0]), S)


def state_size(ctrl, n) -> int:
    """The order of the kind's :meth:`~kdm_sweep.controllers.Controller.realisation` at
    ``n`` joints (its shape only, nothing computed): Φ has twice as many zeros."""
    f64 = jnp.zeros(()).dtype
    sds = lambda *shape: jax.ShapeDtypeStruct(shape, f64)  # noqa: E731
    p = Point(sds(6, n), sds(n, n), sds(n, n), sds(n, n), sds(n, n), sds(6, 6))
    return jax.eval_shape(ctrl.realisation, p)[0].shape[-1]


# --------------------------------------------------------------------------- the stages
def kinematics(cfg, contacts) -> Stage:
    """J, M, the contact offsets and the rank of J at each configuration."""
    robot = cfg.robot
    ct = jnp.asarray(contacts)

    def kernel(q):
        J = robot.jacobian(q, cfg.point, cfg.frame)
        M = robot.inertia(q)
        M = 0.5 * (M + M.T)
        p = robot.expression_point(q, cfg.point)
        r = jax.vmap(lambda c: robot.contact_point(q, c) - p)(ct)
        if cfg.frame == "tool":  # offsets in the Jacobian's axes
            r = r @ robot.tool_pose(q)[1]
        return Kinematics(J, M, r, cond.sigma_max_sym(M), cond.full_column_rank(J))

    return Stage("kinematics", ("q",), kernel, lapack_free=True, variables=(
        VariableSpec("sigma_max_M", 3, attrs={"long_name": "largest singular value of M(q)"}),))


def conditions() -> Stage:
    """Assumption 1 and C1 of Prop. 3 (SPEC §6)."""
    def kernel(kin: Kinematics, S):
        return (cond.assumption1(kin.J, S, j_full=kin.rank_full), cond.c1_holds(kin.J, S),
                cond.c1_residual(kin.J, S))

    return Stage("conditions", ("config", "selection"), kernel, lapack_free=True, variables=(
        VariableSpec("assumption1", 0, "i1", dict(BOOL_ATTRS, long_name="rank J = n and rank RJ = n")),
        VariableSpec("c1_holds", 1, "i1", dict(BOOL_ATTRS, long_name="S J = J (Prop. 3, C1)")),
        VariableSpec("c1_residual", 2, attrs={"long_name": "max|SJ - J| / max|J|"})))


def prop2(omega) -> Stage:
    """Prop. 2: (21 a–d), the closed form (24) and Property 1 on ``Y_τ`` (20), whatever the
    sweep's controller kind. The numeric verdict is LAPACK-free, certified, with the
    ``eigvalsh`` reference as fallback."""
    om = jnp.asarray(omega)

    def common(kin, g):
        Kp, Ki, B = gain_matrices(g, kin.M.shape[0])
        return kin.M, Kp, Ki, B, cond.prop2_analytic(kin.M, B, Kp, Ki), cond.prop2_margin(kin.M, g[2], g[0], g[1])

    def kernel(kin, g):  # + verified flag
        M, Kp, Ki, B, ana, margin = common(kin, g)
        num, good = joint_torque_passivity_fast(M, B, Kp, Ki, om)
        return ana, num, margin, good

    def fallback(kin, g):
        M, Kp, Ki, B, ana, margin = common(kin, g)
        return ana, joint_torque_passivity(M, B, Kp, Ki, om)[2], margin

    return Stage("prop2", ("config", "gains"), kernel, fallback=fallback, lapack_free=True, lanes=len(omega),
                 variables=(
                     VariableSpec("prop2_analytic", 0, "i1", dict(BOOL_ATTRS, long_name="conditions (21 a-d)")),
                     VariableSpec("prop2_numeric", 1, "i1", dict(BOOL_ATTRS, long_name="Property 1 on Y_tau (20)")),
                     VariableSpec("prop2_margin", 2, attrs={"long_name": "b (kp+1)/ki - sigma_max(M) (24)"})))


def kind_conditions(cfg) -> Stage | None:
    """The controller kind's own conditions over configuration × gains
    (:meth:`~kdm_sweep.controllers.Controller.gain_conditions`); None if it has none."""
    conds = cfg.controller.gain_conditions()
    if not conds:
        return None

    def kernel(kin, g):
        return tuple(c.fn(kin.M, g) for c in conds)

    return Stage("kind_conditions", ("config", "gains"), kernel, variables=tuple(
        VariableSpec(c.name, i, c.dtype, dict(BOOL_ATTRS, long_name=c.long_name) if c.dtype == "i1"
                     else {"long_name": c.long_name}) for i, c in enumerate(conds)))


def passivity(cfg, omega) -> Stage:
    """Property 1 of the controller's admittance on the sweep's ω grid (SPEC §4), by its own
    kernel. With the exact test (``frequency.exact``, default) its variables are the
    ``_grid`` ones, the kernel also refines the global index over the band
    (:meth:`~kdm_sweep.controllers.Controller.passivity_refined`, passed on to
    :func:`passivity_exact`, which stores the plain names)."""
    ctrl, om = cfg.controller, jnp.asarray(omega)
    tag, what = ("_grid", " on the omega grid") if cfg.exact_passivity else ("", "")
    if cfg.exact_passivity:
        plan = exact.index_plan(omega)
        kernel = lambda kin, g, S: ctrl.passivity_refined(point(kin.J, kin.M, g, S), om, plan)  # noqa: E731
        fallback = lambda kin, g, S: ctrl.passivity_refined(point(kin.J, kin.M, g, S), om, plan, fast=False)[:5]  # noqa: E731
        lanes = exact.index_lanes(plan)
    else:
        kernel = lambda kin, g, S: ctrl.passivity(point(kin.J, kin.M, g, S), om)  # noqa: E731
        fallback = lambda kin, g, S: ctrl.passivity_reference(point(kin.J, kin.M, g, S), om)  # noqa: E731
        lanes = len(omega)
    return Stage(
        "passivity", ("config", "gains", "selection"), kernel, fallback=fallback,
        lapack_free=ctrl.lapack_free("passivity", cfg.n), lanes=lanes, defined_only=True, variables=(
            VariableSpec("passivity_index" + tag, 0, attrs={"long_name": "min of nu" + what}, masked=True),
            VariableSpec("passivity_omega" + tag, 1, attrs={"long_name": "omega at the min" + what, "units": "rad/s"},
                         masked=True),
            VariableSpec("passive" + tag, 2, "i1", dict(BOOL_ATTRS, long_name="Property 1 verdict" + what),
                         masked=True)))


def passivity_zeros(cfg, omega) -> Stage:
    """The breakpoints of the exact test where the grid verdict is passive (``gate``): the
    kernel gives each point's realisation and band, the ``host`` step the zeros of Φ by
    NumPy (:func:`~kdm_sweep.physics.exact_passivity.breakpoints_host`): no LAPACK in a
    compiled kernel; kept in the chunk files, not in the result."""
    ctrl, om, nb = cfg.controller, jnp.asarray(omega), 2 * state_size(cfg.controller, cfg.n) + 2

    def skipped(prior):
        m = len(prior[0])
        return [np.ones((m, nb)), np.zeros(m)]

    return Stage("passivity_zeros", ("config", "gains", "selection"),
                 lambda kin, g, S, grid: ctrl.passivity_zeros(point(kin.J, kin.M, g, S), om),
                 lapack_free=ctrl.lapack_free("passivity", cfg.n), defined_only=True, prior=("passivity",), gate=2,
                 skipped=skipped, host=lambda out: list(exact.breakpoints_host(*out)))


def passivity_exact(cfg, omega) -> Stage:
    """Property 1 decided over the whole axis without a grid
    (:mod:`kdm_sweep.physics.exact_passivity`), computed only where the grid verdict is
    passive (``gate``), from the grid stage's outputs and the breakpoints of
    :func:`passivity_zeros`; elsewhere the grid's 0 is final and the index is the grid
    stage's refined one (:func:`~kdm_sweep.physics.exact_passivity.skipped_verdict`)."""
    ctrl, om = cfg.controller, jnp.asarray(omega)

    def run(kin, g, S, prior, fast):
        return ctrl.passivity_exact(point(kin.J, kin.M, g, S), om, prior[:5], prior[5:], fast=fast)

    return Stage(
        "passivity_exact", ("config", "gains", "selection"), lambda *a: run(*a, True),
        fallback=lambda *a: run(*a, False)[:4],
        lapack_free=ctrl.lapack_free("passivity", cfg.n), defined_only=True, prior=("passivity", "passivity_zeros"),
        gate=2, skipped=exact.skipped_verdict, variables=(
            VariableSpec("passivity_index", 0, attrs={"long_name": "inf of nu over [omega_1, omega_W], refined"},
                         masked=True),
            VariableSpec("passivity_omega", 1, attrs={"long_name": "omega at the inf", "units": "rad/s"},
                         masked=True),
            VariableSpec("passive", 2, "i1", dict(BOOL_ATTRS, long_name="Property 1 verdict, grid-free"),
                         masked=True),
            VariableSpec("passive_certified", 3, "i1", dict(
                BOOL_ATTRS, long_name="1: passive decided grid-free; 0: Phi singular for all s, grid and tails"),
                masked=True)))


def closed_loop(cfg) -> Stage:
    """The closed loop with the spring/damper at each contact (SPEC §5): the kind's certified
    fast path (:meth:`~kdm_sweep.controllers.Controller.closed_loop_fast`), ``eig`` at the
    points it does not certify."""
    ctrl = cfg.controller
    De = env.environment_matrix(cfg.damping, cfg.rotational_damping)

    def args(kin: Kinematics, g, S, ci, k):
        return point(kin.J, kin.M, g, S), kin.r[ci], env.environment_matrix(k, cfg.rotational_stiffness), De

    return Stage("closed_loop", ("config", "gains", "selection", "contact", "stiffness"),
                 lambda *a: ctrl.closed_loop_fast(*args(*a)), fallback=lambda *a: ctrl.closed_loop_reference(*args(*a)),
                 lapack_free=ctrl.lapack_free("closed_loop", cfg.n), defined_only=True, variables=(
                     VariableSpec("spectral_abscissa", 0, attrs={"long_name": "max Re eig(A)", "units": "1/s"},
                                  masked=True),
                     VariableSpec("stability_class", 1, "i1", {
                         "flag_values": np.array(env.FLAG_VALUES, np.int8), "flag_meanings": env.FLAG_MEANINGS,
                         "long_name": "closed-loop stability with the environment"},
                         undefined_code=env.UNDEFINED)))
