"""Find the passive selections of a robot: where C1 (``S J = J``) holds (Prop. 3).

A selection ``S`` of n of the 6 wrench components can make force control passive
only if ``S J = J``: the 6 − n unselected rows of ``J`` are zero (C1). Whether a
row of ``J`` vanishes depends on where the Jacobian is expressed (the expression
point and the reference frame), so this module searches a set of points along the
instrument / tool line, in base and tool axes, for the selections that satisfy C1
over a *whole* configuration grid and Assumption 1 (rank ``SJ`` = n) at every
grid point. The canonical example is the MC2E at its fulcrum in tool axes: the
material point at the trocar moves only along the instrument (``v = ḋ4 u``, and
``u`` is the tool z axis), so ``fx`` and ``fy`` are free and ``fz,mx,my,mz``
satisfies C1 for n = 4.

How it works (all costs per grid, not per selection):

1. One ``jit(vmap(...))`` of the robot's tool-point Jacobian (base axes), the
   tool orientation ``R``, the line direction and (mc2e) the fulcrum offset, over
   the configuration grid, in chunks (:func:`kdm_sweep.engine.batching.evaluate`).
2. For each expression point and frame, ``J = [blockdiag(Rᵀ, Rᵀ)] T(r) J_tip``
   (:func:`kdm_sweep.physics.kinematics.change_point` / ``change_frame``, the maps
   :meth:`kdm_sweep.robots.Robot.jacobian` applies) with the offset ``r`` a traced
   array, so moving along the line never recompiles. ``r`` is ``0`` at the tip,
   ``fulcrum − tip`` at the fulcrum and ``−δ·line_direction`` at the distance δ
   from the tip, as in :meth:`Robot.expression_point`.
3. The relative size of each row, ``max_j |J_rj| / max|J|``, worst over the grid.
   Since ``(SJ − J)`` is ``−J`` on the unselected rows and 0 elsewhere, the worst
   C1 residual of a selection (``max`` over the grid of
   :func:`kdm_sweep.physics.conditions.c1_residual`) is the largest of these six numbers
   over its unselected rows — exactly, not as a bound. A selection can pass only
   if all its unselected rows are zero rows (≤ ``tol``).
4. Assumption 1 (:func:`kdm_sweep.physics.conditions.assumption1`) over the grid, only for
   the selections that pass C1 and for the best near-miss of each point/frame.

Results are rows (dicts) with keys ``point`` (a label: ``"tip"``, ``"fulcrum"``,
``"0.100 m from tip"``, landmarks such as the one_dof pivot named in brackets),
``point_spec`` (the value to put in a sweep file's ``[expression] point``: the
string, or the float ``distance_from_tip``), ``frame``, ``selection`` (canonical
label), ``worst_residual``, ``c1_holds``, ``assumption1_everywhere`` and
``limiting`` (the unselected component with the largest residual: the one that
breaks C1 in a near-miss).
"""

from __future__ import annotations

import itertools
import math

import jax.numpy as jnp
import numpy as np

from ..numerics import ties
from ..physics.conditions import C1_TOL, RANK_TOL, assumption1
from ..io.config import COMPONENTS, IDENTITY_LABEL, SweepConfig, selection_label, selection_matrix
from ..physics.kinematics import change_frame, change_point
from ..engine.batching import evaluate
from ..robots.base import Robot

FRAMES = ("base", "tool")
DEFAULT_N_LINE = 8
RESIDUAL_HEADER = "worst ‖SJ − J‖ (relative)"


# --------------------------------------------------------------------------- points
def candidate_points(robot: Robot, n_line: int = DEFAULT_N_LINE) -> list:
    """Expression points searched along the instrument / tool line (``point`` values
    of :meth:`Robot.jacobian`): the robot's named points (``"tip"``, mc2e's
    ``"fulcrum"``, exact whatever the configuration) and the distances from the tip of
    :meth:`Robot.line_points` (mc2e: ``linspace(0, L, n_line)`` without the tip; one_dof:
    from the sensor through the pivot to as far on the other side; serial: both sides
    of the tool point along the tool z axis)."""
    return list(robot.named_points) + [float(d) for d in robot.line_points(n_line)]


def point_label(robot: Robot, point) -> str:
    """:meth:`Robot.point_label`: ``"tip"``, ``"fulcrum"`` or ``"0.100 m from tip"``
    (landmarks such as the one_dof pivot or the mc2e handle named in brackets)."""
    return robot.point_label(point)


# --------------------------------------------------------------------------- Jacobians
_LINE_KERNELS: dict = {}  # id(robot) -> (robot, kernel): the same function, so it compiles once per robot


def _line_kernel(robot: Robot):
    hit = _LINE_KERNELS.get(id(robot))
    if hit is not None and hit[0] is robot:
        return hit[1]
    if len(_LINE_KERNELS) >= 16:
        _LINE_KERNELS.pop(next(iter(_LINE_KERNELS)))
    named = [p for p in robot.named_points if p != "tip"]

    def kern(q):
        p, R = robot.tool_pose(q)
        J = robot.tool_jacobian(q)
        ell = robot.line_direction(q)
        offsets = [robot.expression_point(q, name) - p for name in named]  # named point - tip
        return J, R, ell, jnp.stack(offsets) if offsets else jnp.zeros((0, 3), q.dtype)
    _LINE_KERNELS[id(robot)] = (robot, kern)
    return kern


def _express(point):
    """Both frames at the point ``tip + r``: ``T(r) J`` and ``blockdiag(Rᵀ, Rᵀ) T(r) J``."""
    J, r, R = point
    Jp = change_point(J, r)
    return Jp, change_frame(Jp, R)


def _assumption1(J, S, tol):
    return assumption1(J, S, tol)


def _as_grid(robot: Robot, Q) -> np.ndarray:
    Q = np.asarray(Q, dtype=np.float64)
    if Q.ndim == 1 and robot.n == 1:
        Q = Q[:, None]
    if Q.ndim != 2 or Q.shape[1] != robot.n or Q.shape[0] == 0:
        raise ValueError(f"Q must have shape (N, {robot.n}) with N >= 1, got {Q.shape}")
    return Q


def _check_points(robot: Robot, points) -> list:
    out = []
    for p in points:
        if isinstance(p, str):
            if p not in robot.named_points:
                raise ValueError(f"{type(robot).__name__} has no point {p!r} "
                                 f"({', '.join(robot.named_points)} or a distance from the tip)")
            out.append(p)
        else:
            d = float(p)
            if not math.isfinite(d):
                raise ValueError(f"distance from the tip must be finite, got {p!r}")
            out.append(d)
    return out


def jacobians(robot: Robot, Q, points=None, frames=FRAMES, chunk_size: int = 512):
    """``{(point, frame): J}`` with J of shape (N, 6, n) over the grid ``Q`` (N, n).

    Equal to ``robot.jacobian(q, point, frame)`` at each row of ``Q`` (to rounding);
    the FK is differentiated once per grid, whatever the number of points.
    """
    Q = _as_grid(robot, Q)
    points = _check_points(robot, candidate_points(robot) if points is None else points)
    for f in frames:
        if f not in FRAMES:
            raise ValueError(f"unknown frame {f!r} (base or tool)")
    Jt, R, ell, rn = evaluate(_line_kernel(robot), [Q], chunk_size)
    named = [p for p in robot.named_points if p != "tip"]
    out = {}
    for p in points:
        if p == "tip":
            r = np.zeros((len(Q), 3))
        elif isinstance(p, str):
            r = rn[:, named.index(p)]
        else:  # Robot.expression_point: tip - δ line_direction
            r = -p * ell
        Jb, Jtool = evaluate(_express, [(Jt, r, R)], chunk_size)
        for f in frames:
            out[(p, f)] = Jb if f == "base" else Jtool
    return out


# --------------------------------------------------------------------------- the search
def _selections(n: int):
    """``(label, unselected row indices)`` for every S ≠ I of n components, canonical order."""
    for keep in itertools.combinations(range(6), n):
        label = selection_label([COMPONENTS[i] for i in keep])
        if label != IDENTITY_LABEL:
            yield label, tuple(i for i in range(6) if i not in keep)


def limiting_component(rr, unselected) -> str:
    """The unselected component with the largest residual ``rr`` (ties to rounding: the
    first in the order fx, fy, fz, mx, my, mz; :mod:`kdm_sweep.numerics.ties`); "" if none."""
    unselected = sorted(unselected)
    if not unselected:
        return ""
    return COMPONENTS[unselected[ties.first_max(np.asarray(rr)[unselected])]]


def row_residuals(J) -> np.ndarray:
    """Worst over the grid of ``max_j |J_rj| / max|J|`` for each of the 6 rows (0 where J = 0)."""
    J = np.asarray(J)
    rowmax = np.max(np.abs(J), axis=-1)  # (N, 6)
    scale = np.max(rowmax, axis=-1, keepdims=True)
    rel = np.divide(rowmax, scale, out=np.zeros_like(rowmax), where=scale > 0)
    return np.max(rel, axis=0)


def scan_selections(robot: Robot, Q, points=None, frames=FRAMES, tol: float = C1_TOL, *,
                    require_assumption1: bool = True, rank_tol: float = RANK_TOL,
                    chunk_size: int = 512) -> tuple[list[dict], list[dict]]:
    """``(found, near_misses)`` over the configuration grid ``Q`` (N, n).

    ``found``: every selection S ≠ I of n components and every point/frame where C1
    holds over the whole grid (worst relative residual ≤ ``tol``) and — unless
    ``require_assumption1=False``, which keeps the C1 passes and flags them —
    Assumption 1 holds at every grid point.
    ``near_misses``: one row per point/frame, the selection with the smallest
    worst residual (ties: the first in canonical order), passing or not.
    """
    Js = jacobians(robot, Q, points, frames, chunk_size)
    n = robot.n
    sels = list(_selections(n))
    found, near = [], []
    a1_cache: dict = {}

    def a1_everywhere(key, J, label):
        if (key, label) not in a1_cache:
            S = selection_matrix(label)
            a1 = evaluate(_assumption1, [J, S[None], np.array([rank_tol])], chunk_size)
            a1_cache[(key, label)] = bool(np.all(a1))
        return a1_cache[(key, label)]

    for (p, f), J in Js.items():
        rr = row_residuals(J)
        base = {"point": point_label(robot, p), "point_spec": p, "frame": f}

        def row(label, unsel, key=(p, f), J=J, rr=rr, base=base):
            worst = float(max(rr[list(unsel)])) if unsel else 0.0
            lim = limiting_component(rr, unsel)
            return dict(base, selection=label, worst_residual=worst, c1_holds=worst <= tol,
                        assumption1_everywhere=a1_everywhere(key, J, label), limiting=lim)

        zero_rows = {i for i in range(6) if rr[i] <= tol}
        for label, unsel in sels:
            if set(unsel) <= zero_rows:
                r = row(label, unsel)
                if r["assumption1_everywhere"] or not require_assumption1:
                    found.append(r)
        if sels:
            worst = [max(rr[list(u)]) if u else 0.0 for _, u in sels]
            near.append(row(*sels[ties.first_min(worst)]))
    return found, near


def distinct(rows, rtol: float = 1e-12) -> list[dict]:
    """Rows merged where they give the same selection with the same worst residual (to
    ``rtol``) and the same limiting component: one row whose ``point`` and ``frame`` list
    every place it stands for (``"tip, fulcrum, 0.050 m from tip"``; ``"base, tool"``),
    in first-seen order. The paper sweep's 18 near misses (9 points x 2 frames, all
    ``fz,mx,my`` with residual sin 0.6) become two: limited by ``fx`` in base axes and
    by ``mz`` in tool axes."""
    groups: list[tuple[dict, list, list]] = []
    for r in rows:
        for head, points, frames in groups:
            if (head["selection"] == r["selection"] and head.get("limiting") == r.get("limiting")
                    and abs(head["worst_residual"] - r["worst_residual"])
                    <= rtol * max(abs(head["worst_residual"]), abs(r["worst_residual"]), 1e-300)):
                break
        else:
            head, points, frames = dict(r), [], []
            groups.append((head, points, frames))
        if r["point"] not in points:
            points.append(r["point"])
        if r["frame"] not in frames:
            frames.append(r["frame"])
    return [dict(head, point=", ".join(map(str, points)), frame=", ".join(frames)) for head, points, frames in groups]


def find_selections(robot: Robot, Q, points=None, frames=FRAMES, tol: float = C1_TOL, **kw) -> list[dict]:
    """The passive-candidate selections (C1 over the grid, Assumption 1 everywhere).

    See :func:`scan_selections` (``points`` default: :func:`candidate_points`).
    """
    return scan_selections(robot, Q, points, frames, tol, **kw)[0]


def near_misses(robot: Robot, Q, points=None, frames=FRAMES, tol: float = C1_TOL, **kw) -> list[dict]:
    """The best selection per point/frame and how far it is from C1 (see :func:`scan_selections`)."""
    return scan_selections(robot, Q, points, frames, tol, **kw)[1]


# --------------------------------------------------------------------------- sweeps
def config_grid(cfg: SweepConfig) -> np.ndarray:
    """The sweep's configuration grid (N, n), as :class:`kdm_sweep.engine.plan.Plan` builds it."""
    from ..engine.plan import Plan

    return Plan(cfg).Q


def config_points(cfg: SweepConfig, n_line: int = DEFAULT_N_LINE) -> list:
    """:func:`candidate_points` of the sweep's robot plus its own ``[expression] point``."""
    pts = candidate_points(cfg.robot, n_line)
    p = cfg.point
    if not any((isinstance(p, str) and p == x) or
               (not isinstance(p, str) and not isinstance(x, str) and math.isclose(p, x, abs_tol=1e-12))
               for x in pts):
        pts.append(p)
    return pts


def scan_selections_for_config(cfg: SweepConfig, n_line: int = DEFAULT_N_LINE, **kw):
    """:func:`scan_selections` over a sweep's robot and configuration grid."""
    kw.setdefault("chunk_size", cfg.chunk_size)
    return scan_selections(cfg.robot, config_grid(cfg), config_points(cfg, n_line), **kw)


def find_selections_for_config(cfg: SweepConfig, n_line: int = DEFAULT_N_LINE, **kw) -> list[dict]:
    """:func:`find_selections` over a sweep's robot and configuration grid."""
    return scan_selections_for_config(cfg, n_line, **kw)[0]


# --------------------------------------------------------------------------- text
def format_table(rows, extra=()) -> str:
    """Aligned text: point, frame, selection, worst ‖SJ − J‖ (relative).

    ``extra``: more row keys to show as columns, e.g. ``("limiting",)``.
    """
    head = ["point", "frame", "selection", RESIDUAL_HEADER] + [_HEADERS.get(k, k) for k in extra]
    body = [[str(r["point"]), str(r["frame"]), str(r["selection"]), f"{r['worst_residual']:.2e}"]
            + [_cell(r.get(k)) for k in extra] for r in rows]
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    fmt = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()  # noqa: E731
    lines = [fmt(head), fmt(["-" * w for w in widths])] + [fmt(b) for b in body]
    if not body:
        lines.append("(none)")
    return "\n".join(lines)


_HEADERS = {"limiting": "limited by", "c1_holds": "C1", "assumption1_everywhere": "A1 everywhere"}


def _cell(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    return "" if v is None else str(v)


def format_report(found, near, tol: float = C1_TOL) -> str:
    """Both tables: the passing selections, then the nearest selection per point/frame."""
    return "\n".join([
        f"selections with S J = J over the grid (C1, tol {tol:g}) and Assumption 1 everywhere:",
        format_table(found), "",
        "nearest selection per point/frame (limited by: the unselected row that breaks C1):",
        format_table(near, extra=("limiting", "c1_holds", "assumption1_everywhere")),
    ])
