"""The sweep engine: grids, chunked ``jit(vmap(kernel))``, masks, results as data.

Each quantity is computed only over the axes it depends on (SPEC §8):

==========================  ==============================================
configuration               J, M, expression point, contact offsets r
configuration × selection   assumption1, c1_holds, c1_residual
configuration × gains       prop2_analytic, prop2_numeric, prop2_margin
conf × gains × selection    passivity_index, passivity_omega, passive
 … × contact × stiffness    spectral_abscissa, stability_class
==========================  ==============================================

``vmap`` and ``jit`` are applied once per quantity, over fixed-size chunks of the
flattened grid (the last chunk is padded), so peak memory follows the chunk size,
not the grid size, and each kernel compiles once.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import closed_loop as cl
from . import conditions as cond
from . import passivity as pas
from .config import SweepConfig, selection_matrix

DEFAULT_OMEGA = np.logspace(-3, 4, 256)


@dataclass
class Variable:
    dims: tuple[str, ...]
    data: np.ndarray
    attrs: dict = field(default_factory=dict)
    mask: np.ndarray | None = None  # True where undefined (stored as _FillValue)


@dataclass
class Result:
    """Coordinates (ordered), variables and root attributes of a finished sweep."""

    coords: dict[str, tuple[np.ndarray, dict]]
    variables: dict[str, Variable]
    attrs: dict
    timings: dict = field(default_factory=dict)


class Progress:
    """A tqdm bar with ETA on a terminal; silent otherwise."""

    def __init__(self, total: int, enabled: bool | None = None):
        if enabled is None:
            enabled = sys.stderr.isatty()
        self.bar = None
        self.timings: dict[str, float] = {}
        self._current, self._t = None, time.perf_counter()
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="pt", unit_scale=True, dynamic_ncols=True, leave=False)

    def stage(self, name: str):
        now = time.perf_counter()
        if self._current is not None:
            self.timings[self._current] = now - self._t
        self._current, self._t = name, now
        if self.bar is not None:
            self.bar.set_description(name)

    def update(self, k: int):
        if self.bar is not None:
            self.bar.update(k)

    def close(self):
        self.stage(None)
        if self.bar is not None:
            self.bar.close()


def map_grid(kernel: Callable, groups, chunk_size: int, progress: Progress | None = None):
    """Evaluate ``kernel(*point_args)`` over the product grid of ``groups``.

    ``groups[g]`` is a pytree of arrays with a common leading axis (the points of
    axis group g); the kernel takes one slice of each. Returns the outputs as a
    pytree of numpy arrays of shape ``(len(g0), len(g1), ...) + out_shape``.
    """
    sizes = tuple(int(jax.tree_util.tree_leaves(g)[0].shape[0]) for g in groups)
    total = math.prod(sizes)
    chunk = max(1, min(chunk_size, total))
    fn = jax.jit(jax.vmap(kernel))
    out_flat = None
    for start in range(0, total, chunk):
        stop = min(start + chunk, total)
        idx = np.arange(start, stop)
        if len(idx) < chunk:
            idx = np.concatenate([idx, np.full(chunk - len(idx), idx[-1])])
        multi = np.unravel_index(idx, sizes)
        args = [jax.tree_util.tree_map(lambda a, m=m: a[m], g) for g, m in zip(groups, multi)]
        res = jax.tree_util.tree_map(np.asarray, fn(*args))
        if out_flat is None:
            out_flat = jax.tree_util.tree_map(
                lambda r: np.empty((total,) + r.shape[1:], r.dtype), res)
        jax.tree_util.tree_map(lambda o, r: o.__setitem__(slice(start, stop), r[: stop - start]),
                               out_flat, res)
        if progress is not None:
            progress.update(stop - start)
    return jax.tree_util.tree_map(lambda o: o.reshape(sizes + o.shape[1:]), out_flat)


def _grid(arrays):
    mesh = np.meshgrid(*arrays, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


def _gain_matrices(g, n):
    eye = jnp.eye(n)
    return g[0] * eye, g[1] * eye, g[2] * eye  # Kp, Ki, B


def run_sweep(cfg: SweepConfig, progress: bool | None = None) -> Result:
    """Compute every quantity of a sweep (SPEC §5-6, §8)."""
    t0 = time.perf_counter()
    robot, n = cfg.robot, cfg.n
    joint_names = [j for j, _ in cfg.joint_axes]
    Q = _grid([v for _, v in cfg.joint_axes])
    G = _grid([v for _, v in cfg.gains])
    Ss = np.stack([selection_matrix(s) for s in cfg.selections])
    Nc, Ng, Ns = len(Q), len(G), len(Ss)
    omega = cfg.omega if cfg.omega is not None else DEFAULT_OMEGA
    om = jnp.asarray(omega)
    contacts = cfg.contact if cfg.contact is not None else np.zeros(1)
    ct = jnp.asarray(contacts)

    total = Nc + Nc * Ns + Nc * Ng + (Nc * Ng * Ns if cfg.has_passivity else 0)
    if cfg.has_closed_loop:
        total += Nc * Ng * Ns * len(cfg.contact) * len(cfg.stiffness)
    bar = Progress(total, progress)
    chunk = cfg.chunk_size

    def kin(q):
        J = robot.jacobian(q, cfg.point, cfg.frame)
        M = robot.inertia(q)
        M = 0.5 * (M + M.T)
        p = robot.expression_point(q, cfg.point)
        r = jax.vmap(lambda c: robot.contact_point(q, c) - p)(ct)
        if cfg.frame == "tool":  # offsets in the Jacobian's axes
            R = robot.tool_pose(q)[1]
            r = r @ R
        sig = jnp.linalg.svd(M, compute_uv=False)[0]
        return J, M, r, sig

    bar.stage("kinematics")
    J, M, R_off, sigM = map_grid(kin, [Q], chunk, bar)

    bar.stage("conditions")
    a1, c1, c1r = map_grid(lambda J_, S: (cond.assumption1(J_, S), cond.c1_holds(J_, S),
                                          cond.c1_residual(J_, S)), [J, Ss], chunk, bar)

    def prop2(M_, g):
        Kp, Ki, B = _gain_matrices(g, n)
        _, _, num = pas.joint_torque_passivity(M_, B, Kp, Ki, om)
        return cond.prop2_analytic(M_, B, Kp, Ki), num, cond.prop2_margin(M_, g[2], g[0], g[1])

    bar.stage("prop2")
    p2a, p2n, p2m = map_grid(prop2, [M, G], chunk, bar)

    cshape = tuple(len(v) for _, v in cfg.joint_axes)
    gshape = tuple(len(v) for _, v in cfg.gains)
    cdims, gdims = tuple(joint_names), ("kp", "ki", "b")
    variables: dict[str, Variable] = {}
    a1_cs = a1.reshape(cshape + (Ns,))
    bool_attrs = {"flag_values": np.array([0, 1], np.int8), "flag_meanings": "false true"}
    variables["assumption1"] = Variable(cdims + ("selection",), a1_cs.astype(np.int8),
                                        dict(bool_attrs, long_name="rank J = n and rank RJ = n"))
    variables["c1_holds"] = Variable(cdims + ("selection",), c1.reshape(cshape + (Ns,)).astype(np.int8),
                                     dict(bool_attrs, long_name="S J = J (Prop. 3, C1)"))
    variables["c1_residual"] = Variable(cdims + ("selection",), c1r.reshape(cshape + (Ns,)),
                                        {"long_name": "max|SJ - J| / max|J|"})
    variables["sigma_max_M"] = Variable(cdims, sigM.reshape(cshape), {"long_name": "largest singular value of M(q)"})
    variables["prop2_analytic"] = Variable(cdims + gdims, p2a.reshape(cshape + gshape).astype(np.int8),
                                           dict(bool_attrs, long_name="conditions (21 a-d)"))
    variables["prop2_numeric"] = Variable(cdims + gdims, p2n.reshape(cshape + gshape).astype(np.int8),
                                          dict(bool_attrs, long_name="Property 1 on Y_tau (20)"))
    variables["prop2_margin"] = Variable(cdims + gdims, p2m.reshape(cshape + gshape),
                                         {"long_name": "b (kp+1)/ki - sigma_max(M) (24)"})
    undefined = ~a1.astype(bool)  # (Nc, Ns)

    if cfg.has_passivity:
        def passivity(JM, g, S):
            J_, M_ = JM
            Kp, Ki, B = _gain_matrices(g, n)
            if cfg.kind == "joint_torque":
                return pas.joint_torque_passivity(M_, B, Kp, Ki, om)
            return pas.force_passivity(J_, M_, B, Kp, Ki, S, om)

        bar.stage("passivity")
        idx, wmin, ok = map_grid(passivity, [(J, M), G, Ss], chunk, bar)
        mask = np.broadcast_to(undefined[:, None, :], idx.shape).reshape(cshape + gshape + (Ns,))
        pdims = cdims + gdims + ("selection",)
        shp = cshape + gshape + (Ns,)
        variables["passivity_index"] = Variable(pdims, idx.reshape(shp), {"long_name": "min over omega of nu"}, mask)
        variables["passivity_omega"] = Variable(pdims, wmin.reshape(shp), {"long_name": "omega at the min", "units": "rad/s"}, mask)
        variables["passive"] = Variable(pdims, ok.reshape(shp).astype(np.int8),
                                        dict(bool_attrs, long_name="Property 1 verdict"), mask)

    if cfg.has_closed_loop:
        K = np.asarray(cfg.stiffness)
        env_rot = (cfg.rotational_stiffness, cfg.damping, cfg.rotational_damping)

        def closed(conf, g, S, ci, k):
            J_, M_, R_ = conf
            Kp, Ki, B = _gain_matrices(g, n)
            Ke = cl.environment_matrix(k, env_rot[0])
            De = cl.environment_matrix(env_rot[1], env_rot[2])
            A = cl.force_state_matrix(J_, M_, B, Kp, Ki, S, R_[ci], Ke, De)
            alpha, lam = cl.spectral_abscissa(A)
            return alpha, cl.stability_class(alpha, lam)

        bar.stage("closed loop")
        alpha, cls = map_grid(closed, [(J, M, R_off), G, Ss, np.arange(len(contacts)), K], chunk, bar)
        shp = cshape + gshape + (Ns, len(contacts), len(K))
        mask = np.broadcast_to(undefined[:, None, :, None, None], alpha.shape).reshape(shp)
        cls = np.where(mask, cl.UNDEFINED, cls.reshape(shp)).astype(np.int8)
        sdims = cdims + gdims + ("selection", "contact", "stiffness")
        variables["spectral_abscissa"] = Variable(sdims, alpha.reshape(shp), {"long_name": "max Re eig(A)", "units": "1/s"}, mask)
        variables["stability_class"] = Variable(sdims, cls, {
            "flag_values": np.array(cl.FLAG_VALUES, np.int8), "flag_meanings": cl.FLAG_MEANINGS,
            "long_name": "closed-loop stability with the environment"})
    bar.close()

    coords: dict[str, tuple[np.ndarray, dict]] = {}
    for (j, v), t in zip(cfg.joint_axes, robot.active_types):
        coords[j] = (v, {"units": "rad" if t == "revolute" else "m", "kind": "joint"})
    units = {"kp": "1", "ki": "1/s", "b": "N m s/rad"}
    for g, v in cfg.gains:
        coords[g] = (v, {"units": units[g], "kind": "gain"})
    coords["selection"] = (np.array(cfg.selections, dtype=object), {"kind": "selection"})
    if cfg.has_closed_loop:
        coords["contact"] = (np.asarray(cfg.contact), {"units": "m", "kind": "contact"})
        coords["stiffness"] = (np.asarray(cfg.stiffness), {"units": "N/m", "kind": "stiffness"})
    if cfg.has_passivity:
        coords["omega"] = (np.asarray(omega), {"units": "rad/s", "kind": "frequency"})

    attrs = {
        "name": cfg.name, "robot": cfg.model, "controller": cfg.kind,
        "expression_point": cfg.point if isinstance(cfg.point, str) else f"distance_from_tip={cfg.point}",
        "expression_frame": cfg.frame, "joints": ",".join(joint_names), "n": n,
        "rotational_stiffness": cfg.rotational_stiffness, "damping": cfg.damping,
        "rotational_damping": cfg.rotational_damping,
    }
    for k, v in robot.landmarks().items():
        attrs[f"landmark_{k}"] = v
    return Result(coords, variables, attrs, {"compute_s": time.perf_counter() - t0, **bar.timings})
