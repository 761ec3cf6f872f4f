"""Closed-loop spectral abscissa at clustered eigenvalues, against an independent oracle.

With small damping the n integral modes of ``force`` control bunch up near
``-ki/(1 + kp)``; a spectral abscissa computed through the characteristic polynomial loses
about three digits there (reported: α = -0.2498291 instead of -0.2500000 on a youBot-like
arm, S = I, kp 3, ki 1, b 0.05, k_t 1000, k_r 5, contact -0.05, q = (0.3, -0.2, -1.3, 1.1,
-1.2)). Required (SPEC §5): α within ε = 1e-9·max(1, max|λ|) of ``eig`` at every point and
identical stability classes.

The oracle is ``benchmarks/cluster_check.py``: the state matrix of SPEC §5 built in NumPy
from Pinocchio's J and M of the shipped youBot URDF, α by ``np.linalg.eigvals``. It is
validated here first: against ``Force().state_matrix`` (only to cross-check the oracle's
matrix, never as the oracle), against python-control's poles, and by its own first-order
error bound. ``python benchmarks/cluster_check.py [--small]`` prints the same comparison.
"""

import importlib.util
import itertools

import numpy as np
import pytest

import kdm_sweep
from helpers import ROOT

pin = pytest.importorskip("pinocchio")

_spec = importlib.util.spec_from_file_location("cluster_check", ROOT / "benchmarks" / "cluster_check.py")
cc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cc)

N = len(cc.JOINTS)
I = np.eye(N)


def _case(q, kp, ki, b, sel, contact, k_t, k_r=5.0, d_t=0.0, d_r=0.0):
    J, M = cc.jacobian_inertia(q)
    K_e, D_e = cc.environment(k_t, k_r, d_t, d_r)
    args = (J, M, kp * I, ki * I, b * I, cc.selection_matrix(sel), cc.contact_offset(contact), K_e, D_e)
    return args, cc.state_matrix(*args)


def _cluster_case():
    c = cc.CLUSTER
    return _case(c["q"], c["kp"], c["ki"], c["b"], c["selection"], c["contact"], c["stiffness"],
                 c["rotational_stiffness"])


CROSS_POINTS = [  # (q, kp, ki, b, selection, contact, k_t, k_r, d_t, d_r)
    (cc.CLUSTER["q"], 3.0, 1.0, 0.05, cc.IDENTITY, -0.05, 1e3, 5.0, 0.0, 0.0),
    ((0.3, 1.0, -2.5, 2.0, 0.5), 1.0, 0.7, 0.2, "fx,fy,fz,mx,mz", 0.3, 1e4, 5.0, 0.0, 0.0),
    ((2.9, 0.8, -1.9, 1.4, -0.4), 0.6, 1.3, 5.0, "fy,fz,mx,my,mz", -0.4, 3e2, 0.0, 4.0, 0.3),
    ((0.0, 1.6, -3.1, 2.7, 1.1), 2.0, 0.5, 0.02, cc.IDENTITY, 0.12, 1e4, 10.0, 1.5, 0.1),
]


# ------------------------------------------------------------------ the oracle itself
@pytest.mark.parametrize("point", CROSS_POINTS, ids=range(len(CROSS_POINTS)))
def test_oracle_state_matrix_equals_the_force_controllers(point):
    """The oracle's A (SPEC §5) and ``Force().state_matrix`` agree entrywise to 1e-10
    relative to max|A| (|A| reaches ~1e6 with k_t = 1e4), with environment damping too."""
    import jax.numpy as jnp

    from kdm_sweep.controllers import Force, Point

    (J, M, Kp, Ki, B, S, r, K_e, D_e), A = _case(*point)
    p = Point(*(jnp.asarray(x) for x in (J, M, Kp, Ki, B, S)))
    Ak = np.asarray(Force().state_matrix(p, jnp.asarray(r), jnp.asarray(K_e), jnp.asarray(D_e)))
    assert Ak.shape == A.shape == (3 * N, 3 * N)
    assert np.abs(Ak - A).max() <= 1e-10 * max(1.0, np.abs(A).max())


def test_oracle_jacobian_is_the_sweeps_and_moves_with_the_contact():
    """Conventions of the oracle (SPEC §1, §2): J at the arm_link_5 origin in its axes equals
    the sweep robot's tip/tool J, and T(r) J is the twist at the contact on the tool z axis."""
    import jax.numpy as jnp

    from kdm_sweep.robots.urdf import URDF

    rob = URDF.from_table({"model": "urdf", "urdf": "youbot_arm", "tool_link": cc.TOOL, "joints": list(cc.JOINTS)})
    for q in [cc.CLUSTER["q"], (2.9, 0.8, -1.9, 1.4, -0.4)]:
        J, M = cc.jacobian_inertia(q)
        np.testing.assert_allclose(np.asarray(rob.jacobian(jnp.asarray(q), "tip", "tool")), J, atol=1e-10)
        np.testing.assert_allclose(np.asarray(rob.inertia(jnp.asarray(q))), M, rtol=1e-10, atol=1e-12)
        # Pinocchio: the velocity of a point fixed to the flange at tool-z offset c
        c = 0.17
        pm, model, iq, iv, fid = cc._pin()
        data = model.createData()
        qf = pm.neutral(model)
        qf[iq] = q
        frame = pm.Frame("probe", model.frames[fid].parentJoint, fid,
                         model.frames[fid].placement * pm.SE3(np.eye(3), np.array([0.0, 0.0, c])),
                         pm.FrameType.OP_FRAME)
        m2 = pm.Model(model)
        pid = m2.addFrame(frame)
        d2 = m2.createData()
        pm.computeJointJacobians(m2, d2, qf)
        pm.updateFramePlacements(m2, d2)
        Jp = pm.getFrameJacobian(m2, d2, pid, pm.LOCAL)[:, iv]  # probe axes = tool axes
        np.testing.assert_allclose(cc.transport(cc.contact_offset(c)) @ J, Jp, atol=1e-12)


@pytest.mark.parametrize("point", CROSS_POINTS[:2], ids=range(2))
def test_oracle_eigenvalues_equal_python_controls_poles(point):
    import control
    from scipy.optimize import linear_sum_assignment

    _, A = _case(*point)
    k = A.shape[0]
    poles = np.asarray(control.ss(A, np.zeros((k, 1)), np.zeros((1, k)), 0.0).poles())
    lam = np.linalg.eigvals(A)
    assert poles.shape == lam.shape
    d = np.abs(lam[:, None] - poles[None, :])
    row, col = linear_sum_assignment(d)
    tol = cc.REL_TOL * max(1.0, np.abs(lam).max())
    assert d[row, col].max() <= tol
    assert abs(poles.real.max() - lam.real.max()) <= tol


def test_the_reported_point_has_the_cluster_and_the_oracle_resolves_it():
    """At the reported point the n integral modes lie within 1e-3 of -ki/(1 + kp) = -0.25
    (the cluster that costs the characteristic polynomial its digits), they are the rightmost
    eigenvalues, and geev's first-order error bound on α is far below ε."""
    _, A = _cluster_case()
    lam = np.linalg.eigvals(A)
    target = -cc.CLUSTER["ki"] / (1 + cc.CLUSTER["kp"])
    near = np.abs(lam - target) < 1e-3
    assert near.sum() == N
    assert lam.real.max() == lam[near].real.max()
    scale = max(1.0, np.abs(lam).max())
    assert cc.eig_error_bound(A) / scale < 1e-3 * cc.REL_TOL


# ------------------------------------------------------------------ kdm_sweep against the oracle
def _message(summary):
    w = summary["worst"]
    return (f"{summary['outside']} of {summary['points']} points outside 1e-9·max(1, max|λ|), "
            f"{summary['class_diff']} classes differ; max |Δα|/max(1, max|λ|) = {summary['max_rel_err']:.3e} at "
            + ", ".join(f"{k}={v}" for k, v in w.items()))


def _check(grid):
    ds = kdm_sweep.run(cc.sweep_text(grid))
    ref = cc.oracle(ds)
    return ds, ref, cc.compare(ds, ref)


@pytest.fixture(scope="module")
def small():
    return _check(cc.SMALL)


def test_small_grid_covers_the_reported_point(small):
    ds, ref, summary = small
    assert summary["points"] == int(np.prod([len(v) for k, v in cc.SMALL.items() if k != "selection"])
                                    * len(cc.SMALL["selection"]))
    ix = cc.cluster_index(ref)
    assert ref["cls"][ix] == 0
    # selections in the order given; the oracle's Assumption 1 agrees with the stored flag
    assert list(ds.selection.values) == cc.SMALL["selection"]
    a1 = ds.assumption1.transpose(*cc.JOINTS, "selection").values
    for idx in itertools.product(*[range(s) for s in a1.shape[:-1]]):
        q = [ds[j].values[i] for j, i in zip(cc.JOINTS, idx)]
        J, _ = cc.jacobian_inertia(q)
        for k, lab in enumerate(ds.selection.values):
            assert bool(a1[idx + (k,)]) == cc.assumption1(J, cc.selection_matrix(str(lab))), (q, lab)


def test_the_reported_point_alpha_is_eigs(small):
    ds, ref, summary = small
    ix = cc.cluster_index(ref)
    scale = max(1.0, ref["lam_max"][ix])
    got = summary["got_alpha"][ix]
    assert abs(got - ref["alpha"][ix]) <= cc.REL_TOL * scale, (got, ref["alpha"][ix])


def test_small_grid_alpha_within_tolerance_of_eig(small):
    summary = small[2]
    assert summary["outside"] == 0, _message(summary)


def test_small_grid_classes_identical(small):
    summary = small[2]
    assert summary["class_diff"] == 0, _message(summary)


@pytest.mark.slow
def test_full_grid_alpha_and_classes_match_eig():
    """The ~78k-point grid of ``python benchmarks/cluster_check.py``."""
    _, _, summary = _check(cc.FULL)
    assert summary["points"] == 78848
    assert summary["outside"] == 0 and summary["class_diff"] == 0, _message(summary)
