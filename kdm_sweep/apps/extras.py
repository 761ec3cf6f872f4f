"""The parts of a result file that the atlas shows besides the maps (issue: atlas).

Enabled per sweep file in ``[atlas]`` (all off by default):

- ``frequency_plots``: ν(ω), λ_min(H(ω)) and λ_max(H(ω)) at the worst defined point
  (smallest passivity index) of each selection, in the spirit of MATLAB's passiveplot;
- ``prop2_plane``: the Prop. 2 gain plane of ``validate prop2`` (σ_max(M),
  b(kp+1)/ki, numeric and analytic verdicts);
- ``finder``: the passive-selection finder's table for the sweep's robot and grid;
- ``experiments``: Experiments 1-3 of §VII-B simulated (robots whose
  :meth:`~kdm_sweep.robots.Robot.paper_experiments` is the paper's, i.e. mc2e).
Each returns coordinates and :class:`~kdm_sweep.io.result.Variable` objects to add to the
result, with dimensions of their own.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..numerics import ties
from ..engine.plan import Plan
from ..engine.stages import point
from ..io.result import Result, Variable
from ..physics import passivity as pas

STR = object


def frequency_curves(plan: Plan, res: Result):
    """``nu_worst``, ``lambda_min_worst``, ``lambda_max_worst`` over (selection, omega): ν on
    the sweep's grid at the point of the lowest grid index (``passivity_index_grid``
    where the exact test ran), so the curve's minimum is that stored index."""
    cfg = plan.cfg
    v = res.variables.get("passivity_index_grid", res.variables["passivity_index"])
    idx = np.where(v.mask, np.inf, v.data)
    Ns = len(plan.S)
    joint_names = [j for j, _ in cfg.joint_axes]
    om = jnp.asarray(plan.omega)
    nu_c, lmin_c, lmax_c, conf, gains, found = [], [], [], [], [], []
    for s in range(Ns):
        sub = np.take(idx, s, axis=-1)
        if not np.isfinite(sub).any():
            found.append(0)
            nu_c.append(np.zeros(len(om)))
            lmin_c.append(np.zeros(len(om)))
            lmax_c.append(np.zeros(len(om)))
            conf.append(np.zeros(len(joint_names)))
            gains.append(np.zeros(3))
            continue
        k = np.unravel_index(ties.first_min(sub), sub.shape)  # ties: the first in C order
        q = np.array([cfg.joint_axes[i][1][k[i]] for i in range(len(joint_names))])
        g = np.array([cfg.gains[i][1][k[len(joint_names) + i]] for i in range(3)])
        J = cfg.robot.jacobian(jnp.asarray(q), cfg.point, cfg.frame)
        M = cfg.robot.inertia(jnp.asarray(q))
        M = 0.5 * (M + M.T)
        p = point(J, M, jnp.asarray(g), jnp.asarray(plan.S[s]))
        Y = lambda x, p=p: cfg.controller.admittance(x, p)  # noqa: E731  (the admittance the sweep tests)
        H = pas.hermitian_part(jax.vmap(lambda w: Y(1j * w))(om))
        lam = np.asarray(jnp.linalg.eigvalsh(H))
        scale = np.abs(lam).max(axis=-1)
        nu_c.append(np.where(scale > 0, lam[:, 0] / np.where(scale > 0, scale, 1), 0.0))
        lmin_c.append(lam[:, 0])
        lmax_c.append(lam[:, -1])
        conf.append(q)
        gains.append(g)
        found.append(1)
    mask = np.broadcast_to(~np.array(found, bool)[:, None], (Ns, len(om)))
    coords = {"joint": (np.array(joint_names, dtype=object), {"kind": "label"}),
              "gain": (np.array(["kp", "ki", "b"], dtype=object), {"kind": "label"})}
    d = ("selection", "omega")
    variables = {
        "nu_worst": Variable(d, np.stack(nu_c), {"long_name": "nu(omega) at the worst point"}, mask),
        "lambda_min_worst": Variable(d, np.stack(lmin_c), {"long_name": "lambda_min(H) at the worst point"}, mask),
        "lambda_max_worst": Variable(d, np.stack(lmax_c), {"long_name": "lambda_max(H) at the worst point"}, mask),
        "worst_config": Variable(("selection", "joint"), np.stack(conf), {"long_name": "configuration of the worst point"},
                                 np.broadcast_to(~np.array(found, bool)[:, None], (Ns, len(joint_names)))),
        "worst_gains": Variable(("selection", "gain"), np.stack(gains), {"long_name": "gains of the worst point"},
                                np.broadcast_to(~np.array(found, bool)[:, None], (Ns, 3))),
    }
    return coords, variables


def prop2_plane():
    """Cases of ``validate prop2`` (reduced size) for the gain-plane page."""
    from .validate import validate_prop2

    rep = validate_prop2(return_cases=True)
    c = rep.extra.pop("cases")
    N = len(c["numeric"])
    coords = {"p2_case": (np.arange(N, dtype=np.int64), {"kind": "case"})}
    b = {"flag_values": np.array([0, 1], np.int8), "flag_meanings": "false true"}
    variables = {
        "p2_sigma_max": Variable(("p2_case",), c["sigma_max"], {"long_name": "sigma_max(M)"}),
        "p2_ratio": Variable(("p2_case",), c["ratio"], {"long_name": "b (kp + 1) / ki"}),
        "p2_numeric": Variable(("p2_case",), c["numeric"].astype(np.int8), dict(b, long_name="Property 1 on Y_tau")),
        "p2_analytic": Variable(("p2_case",), c["analytic"].astype(np.int8), dict(b, long_name="(21 a-d)")),
    }
    attrs = {"p2_confusion": str(rep.confusion), "p2_max_disagreement_distance": rep.max_disagreement_distance}
    return coords, variables, attrs


def finder_table(cfg):
    from . import finder

    found, near = finder.scan_selections_for_config(cfg)
    rows = [dict(r, found=1) for r in found] + [dict(r, found=0) for r in finder.distinct(near)]
    N = len(rows)
    coords = {"finder_row": (np.arange(N, dtype=np.int64), {"kind": "row"})}
    s = lambda key: np.array([str(r[key]) for r in rows], dtype=object)  # noqa: E731
    variables = {
        "finder_point": Variable(("finder_row",), s("point")),
        "finder_frame": Variable(("finder_row",), s("frame")),
        "finder_selection": Variable(("finder_row",), s("selection")),
        "finder_residual": Variable(("finder_row",), np.array([float(r["worst_residual"]) for r in rows])),
        "finder_found": Variable(("finder_row",), np.array([r["found"] for r in rows], np.int8),
                                 {"flag_values": np.array([0, 1], np.int8), "flag_meanings": "near_miss found"}),
    }
    return coords, variables


def experiments(cfg):
    """Experiments 1-3 (§VII-B) of the paper, linearised and nonlinear loops; and the map of
    the time from the switch A -> B to saturation (Exp. 2 protocol) over the PI-output
    scale c × k_t, in continuous time and with 1 ms ZOH sampling + one sample of delay
    (:func:`kdm_sweep.apps.simulate.saturation_map`)."""
    from .simulate import MAP_SAMPLE_TIME, saturation_map, saturation_map_variables, simulate_experiments

    robot = cfg.robot.paper_experiments()
    k = float(cfg.stiffness[0]) if cfg.stiffness is not None else 1000.0
    out = simulate_experiments(robot=robot, stiffness=k, rotational_stiffness=cfg.rotational_stiffness)
    coords = {
        "scenario": (np.array(out["scenario"], dtype=object), {"kind": "label"}),
        "model": (np.array(out["model"], dtype=object), {"kind": "label"}),
        "time": (np.asarray(out["time"]), {"units": "s", "kind": "time"}),
        "sim_joint": (np.array(list(out["joint_names"]), dtype=object), {"kind": "label"}),
        "component": (np.array(["fx", "fy", "fz", "mx", "my", "mz"], dtype=object), {"kind": "label"}),
    }
    V = Variable
    variables = {
        "sim_tau_d": V(("scenario", "model", "time", "sim_joint"), np.asarray(out["tau_d"]), {"long_name": "desired joint torque"}),
        "sim_tau_meas": V(("scenario", "model", "time", "sim_joint"), np.asarray(out["tau_meas"]), {"long_name": "measured joint torque J^T S w_e"}),
        "sim_w_d": V(("scenario", "model", "time", "component"), np.asarray(out["w_d"]), {"long_name": "desired wrench at P"}),
        "sim_w_e": V(("scenario", "model", "time", "component"), np.asarray(out["w_e"]), {"long_name": "measured wrench at P"}),
        "sim_q": V(("scenario", "model", "time", "sim_joint"), np.asarray(out["q"]), {"long_name": "joint positions"}),
        "sim_growth_rate": V(("scenario", "model"), np.nan_to_num(out["growth_rate"]), {"units": "1/s"},
                             ~np.isfinite(out["growth_rate"])),
        "sim_saturation_time": V(("scenario", "model"), np.nan_to_num(out["saturation_time"]),
                                 {"units": "s", "long_name": "first time the command reaches tau_max"},
                                 ~np.isfinite(out["saturation_time"])),
        "sim_max_force": V(("scenario", "model"), np.asarray(out["max_force"]), {"units": "N"}),
    }
    if "alpha" in out:
        variables["sim_alpha"] = V(("scenario",), np.asarray(out["alpha"]), {"units": "1/s", "long_name": "linear spectral abscissa"})
    attrs = {f"sim_{k}": (np.asarray(v) if isinstance(v, list) else v) for k, v in out["params"].items()}

    # the saturation map: continuous time, and sampled (1 ms ZOH, one sample of delay)
    maps = [saturation_map(robot=robot, sample_time=0.0, delay=False),
            saturation_map(robot=robot, sample_time=MAP_SAMPLE_TIME, delay=True)]
    c2, v2, a2 = saturation_map_variables(maps)
    coords.update(c2)
    variables.update(v2)
    attrs.update(a2)
    return coords, variables, attrs


def add_extras(cfg, res: Result, flags: dict) -> Result:
    """Compute the enabled extras and add them to ``res`` (in place)."""
    plan = Plan(cfg)
    if flags.get("frequency_plots") and "passivity_index" in res.variables:
        c, v = frequency_curves(plan, res)
        res.coords.update(c)
        res.variables.update(v)
    if flags.get("prop2_plane"):
        c, v, a = prop2_plane()
        res.coords.update(c)
        res.variables.update(v)
        res.attrs.update(a)
    if flags.get("finder"):
        c, v = finder_table(cfg)
        res.coords.update(c)
        res.variables.update(v)
    if flags.get("experiments") and cfg.robot.paper_experiments() is not None:
        c, v, a = experiments(cfg)
        res.coords.update(c)
        res.variables.update(v)
        res.attrs.update(a)
    return res
