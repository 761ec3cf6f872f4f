"""Controller kinds and robot models are objects found through registries.

- A toy controller kind registered from the test suite alone (no edit of the package)
  runs a whole sweep, as pyhf's custom-modifier test does.
- Generic oracle tests over every registered kind: the closed forms of Property 1
  against limits of the kind's own admittance, the passivity kernel against NumPy
  ``eigvalsh``, the closed loop against NumPy ``eig``, and the state matrix against the
  admittance (``det(I + Y(λ) Z_e(λ)) = 0`` at every closed-loop eigenvalue).
- Generic tests over every registered robot model: autodiff Jacobians against finite
  differences, SPD inertia, expression points.
- No module but the registries dispatches on a kind's or a model's name string.
"""

import ast
import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import kdm_sweep
from kdm_sweep import controllers, robots
from kdm_sweep.controllers import Controller, Point
from kdm_sweep.io import keys
from kdm_sweep.numerics import hurwitz as hurwitz
from kdm_sweep.physics import environment as env

from helpers import small_paper

ROOT = Path(__file__).resolve().parents[1]
KINDS = sorted(controllers.REGISTRY)
MODELS = sorted(robots.REGISTRY)
OMEGA = np.logspace(-3, 4, 96)
ROBOT = robots.MC2E(active=("theta1", "theta2", "d4"), frozen=(("theta3", 0.3),))
CONFIGS = [(0.2, -0.1, 0.08), (-0.5, 0.4, 0.12)]
LABELS = ["fx,fy,fz", "fz,mx,my", "fx,fy,fz,mx,my,mz"]


def _np_T(r):
    """T(r) = [[I, -[r]x], [0, I]] (SPEC §1), NumPy."""
    T = np.eye(6)
    T[:3, 3:] = -np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    return T


def _sel(label):
    names = label.split(",")
    return np.diag([1.0 if c in names else 0.0 for c in ("fx", "fy", "fz", "mx", "my", "mz")])


def _points(kind):
    """(controller, Point, contact offset r) over a few configurations, selections and gains."""
    ctrl = controllers.REGISTRY[kind].example(3)
    labels = LABELS if ctrl.selects else LABELS[-1:]
    rng = np.random.default_rng(11)
    out = []
    for q in CONFIGS:
        qj = jnp.asarray(q)
        J, M = np.asarray(ROBOT.jacobian(qj)), np.asarray(ROBOT.inertia(qj))
        M = 0.5 * (M + M.T)
        for label in labels:
            kp, ki, b = rng.uniform(0.3, 2.0), rng.uniform(0.5, 3.0), rng.uniform(10.0, 60.0)
            p = Point(*(jnp.asarray(x) for x in (J, M, kp * np.eye(3), ki * np.eye(3), b * np.eye(3), _sel(label))))
            r = np.asarray(ROBOT.contact_point(qj, 0.2) - ROBOT.expression_point(qj, "tip"))
            out.append((ctrl, p, r))
    return out


# the kernels under test, jitted once per kind (a controller is a pytree: an argument)
_admittance = jax.jit(lambda ctrl, p, s: jax.vmap(lambda x: ctrl.admittance(x, p))(s))
_passivity = jax.jit(lambda ctrl, p, om: ctrl.passivity(p, om))
_reference = jax.jit(lambda ctrl, p, om: ctrl.passivity_reference(p, om))
_closed_loop = jax.jit(lambda ctrl, p, r, Ke, De: ctrl.closed_loop(p, r, Ke, De))
_state_matrix = jax.jit(lambda ctrl, p, r, Ke, De: ctrl.state_matrix(p, r, Ke, De))


def _Y(ctrl, p, s):
    """Y at one complex s, or at each of an array of them."""
    s = np.asarray(s, complex)
    Y = np.asarray(_admittance(ctrl, p, jnp.asarray(np.atleast_1d(s))))
    return Y[0] if s.ndim == 0 else Y


# ------------------------------------------------------------------ a kind from the test suite
class ToyDamper(Controller):
    """A toy kind: joint damping only, ``τ_c = -c q̇``; ``Y(s) = J (Ms + B + c I)⁻¹ Jᵀ``."""

    extra_damping: float = 1.0

    name = "toy_damper"
    keys = ("extra_damping",)

    @classmethod
    def from_table(cls, table, n):
        return cls(keys.number(table.get("extra_damping", 1.0), "controller.extra_damping", nonneg=True))

    def _Bc(self, p):
        return p.B + self.extra_damping * jnp.eye(p.M.shape[0])

    def admittance(self, s, p):
        return p.J @ jnp.linalg.solve(s * p.M + self._Bc(p), p.J.T)

    def closed_forms(self, p):
        return (jnp.linalg.eigvals(-jnp.linalg.solve(p.M, self._Bc(p))), jnp.zeros((6, 6)),
                p.J @ jnp.linalg.solve(p.M, p.J.T))

    def realisation(self, p):  # x = q̇: M q̈ = -Bc q̇ + Jᵀ u, v = J q̇
        Minv = jnp.linalg.inv(p.M)
        return -Minv @ self._Bc(p), Minv @ p.J.T, p.J

    def state_matrix(self, p, r, K_e, D_e):
        n = p.M.shape[0]
        _, _, Ga, GaD = env.contact_terms(p.J, r, K_e, D_e)
        Minv = jnp.linalg.inv(p.M)
        return jnp.block([[jnp.zeros((n, n)), jnp.eye(n)], [-Minv @ Ga, -Minv @ (self._Bc(p) + GaD)]])


@pytest.fixture
def toy():
    controllers.register(ToyDamper)
    yield ToyDamper
    controllers.unregister("toy_damper")


def _toy_text(extra="extra_damping = 3.0"):
    text = small_paper(theta1="[-0.3, 0.4]", theta2="[0.2]", contact="[0.0, 0.08, 0.35]",
                       omega='{ start = 1e-2, stop = 1e3, num = 24, spacing = "log" }')
    return text.replace('kind = "force"', f'kind = "toy_damper"\n{extra}')


def test_a_kind_registered_from_the_tests_runs_a_sweep(toy):
    cfg = kdm_sweep.parse_sweep(_toy_text())
    assert isinstance(cfg.controller, ToyDamper) and cfg.controller.extra_damping == 3.0
    res = kdm_sweep.run_sweep(cfg, progress=False)
    assert res.attrs["controller"] == "toy_damper"
    p, idx = res.variables["passive"], res.variables["passivity_index"]
    assert np.all(p.data[~p.mask] == 1)  # a damper is positive real
    # the index at one point against NumPy: H = Y + Yᴴ of J (jωM + B + cI)⁻¹ Jᵀ
    q = [res.coords[j][0][0] for j in ("theta1", "theta2", "d4")]
    J = np.asarray(cfg.robot.jacobian(jnp.asarray(q)))
    M = np.asarray(cfg.robot.inertia(jnp.asarray(q)))
    M = 0.5 * (M + M.T)
    nu = []
    for w in cfg.omega:
        Y = J @ np.linalg.solve(1j * w * M + (50.0 + 3.0) * np.eye(3), J.T)
        lam = np.linalg.eigvalsh(Y + Y.conj().T)
        nu.append(lam[0] / np.abs(lam).max())
    s = list(res.coords["selection"][0]).index("fx,fy,fz,mx,my,mz")
    assert abs(idx.data[0, 0, 0, 0, 0, 0, s] - min(nu)) < 1e-12
    # the closed loop against NumPy eig at one point (a point clamp at the handle)
    c = res.variables["stability_class"]
    r = np.asarray(cfg.robot.contact_point(jnp.asarray(q), 0.35) - cfg.robot.expression_point(jnp.asarray(q), "tip"))
    Jc = _np_T(r) @ J
    Ga = Jc.T @ np.diag([1000.0] * 3 + [0.0] * 3) @ Jc
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-np.linalg.solve(M, Ga), -np.linalg.solve(M, 53.0 * np.eye(3))]])
    lam = np.linalg.eigvals(A)
    eps = 1e-9 * max(1.0, np.abs(lam).max())
    want = 2 if lam.real.max() > eps else (0 if lam.real.max() < -eps else 1)
    assert c.data[0, 0, 0, 0, 0, 0, s, 2, 0] == want


def test_a_registered_kind_gets_key_path_errors(toy):
    with pytest.raises(kdm_sweep.ConfigError, match=r"^controller\.extra_damping: must be >= 0"):
        kdm_sweep.parse_sweep(_toy_text("extra_damping = -1.0"))
    with pytest.raises(kdm_sweep.ConfigError, match=r"^controller\.damper: unknown key"):
        kdm_sweep.parse_sweep(_toy_text("damper = 1.0"))
    with pytest.raises(kdm_sweep.ConfigError, match="toy_damper"):  # listed among the choices
        kdm_sweep.parse_sweep(_toy_text().replace('kind = "toy_damper"', 'kind = "toy"'))


def test_registering_needs_a_controller_with_a_name():
    with pytest.raises(TypeError):
        controllers.register(dict)
    with pytest.raises(TypeError):
        robots.register(ToyDamper)


# ------------------------------------------------------------------ generic oracles, every kind
@pytest.mark.parametrize("kind", KINDS)
def test_parameters_parse_and_are_pytrees(kind):
    cls = controllers.REGISTRY[kind]
    assert cls.from_table({}, 3) == cls()
    ex = cls.example(3)
    assert isinstance(ex, cls) and hash(ex) == hash(cls.example(3))
    leaves, tree = jax.tree_util.tree_flatten(ex)
    assert jax.tree_util.tree_unflatten(tree, leaves) == ex
    assert all(isinstance(k, str) for k in cls.keys)


@pytest.mark.parametrize("kind", KINDS)
def test_closed_forms_are_the_limits_of_the_admittance(kind):
    """Residue at s = 0: lim s Y(s) (Richardson, s = 1e-5); Markov parameter: lim s Y(s) at
    s -> ∞ (s = 1e6); each finite pole: |Y| blows up there."""
    for ctrl, p, _ in _points(kind):
        poles, K0, markov = (np.asarray(x) for x in ctrl.closed_forms(p))
        scale = np.abs(_Y(ctrl, p, 1.0j)).max()
        f = lambda s: s * _Y(ctrl, p, s)  # noqa: E731
        s0 = 1e-5
        np.testing.assert_allclose(2 * f(s0) - f(2 * s0), K0, atol=1e-5 * max(scale, np.abs(K0).max()))
        s1 = 1e6
        np.testing.assert_allclose(2 * f(2 * s1) - f(s1), markov, rtol=1e-6, atol=1e-9 * np.abs(markov).max())
        for pole in poles:
            near = np.linalg.norm(_Y(ctrl, p, pole * (1 + 1e-7)), 2)
            away = np.linalg.norm(_Y(ctrl, p, pole * (1 + 1e-1)), 2)
            assert near > 1e3 * away, (kind, pole)


@pytest.mark.parametrize("kind", KINDS)
def test_passivity_kernel_against_numpy_eigvalsh(kind):
    om = jnp.asarray(OMEGA)
    for ctrl, p, _ in _points(kind):
        idx, w, passive, verified = (np.asarray(x) for x in _passivity(ctrl, p, om))
        H = _Y(ctrl, p, 1j * OMEGA)
        lam = np.linalg.eigvalsh(H + np.conj(np.swapaxes(H, -1, -2)))
        scale = np.abs(lam).max(-1)
        nu = np.where(scale > 0, lam[:, 0] / np.where(scale > 0, scale, 1), 0.0)
        ref_idx, ref_w, ref_passive = (np.asarray(x) for x in _reference(ctrl, p, om))
        assert abs(ref_idx - nu.min()) < 1e-9
        if verified:
            assert abs(idx - nu.min()) < 1e-9 and bool(passive) == bool(ref_passive)
            assert w == OMEGA[np.argmin(nu)] or abs(nu[OMEGA == w][0] - nu.min()) < 1e-9


@pytest.mark.parametrize("kind", KINDS)
def test_closed_loop_against_numpy_eig(kind):
    De = np.diag([5.0] * 3 + [0.5] * 3)
    for ctrl, p, r in _points(kind):
        for kt in (1e3, 1e4):
            Ke = np.diag([kt] * 3 + [2.0] * 3)
            args = (p, jnp.asarray(r), jnp.asarray(Ke), jnp.asarray(De))
            lam = np.linalg.eigvals(np.asarray(_state_matrix(ctrl, *args)))
            alpha, cls = (np.asarray(x) for x in _closed_loop(ctrl, *args))
            eps = 1e-9 * max(1.0, np.abs(lam).max())
            assert abs(alpha - lam.real.max()) <= eps, (kind, alpha, lam.real.max())
            want = 2 if lam.real.max() > eps else (0 if lam.real.max() < -eps else 1)
            assert int(cls) == want


@pytest.mark.parametrize("kind", KINDS)
def test_state_matrix_is_the_feedback_of_the_admittance(kind):
    """At every nonzero eigenvalue λ of the closed-loop state matrix, ``I + Y(λ) Z_e(λ)`` is
    singular, ``Z_e(s) = T(r)ᵀ (K_e/s + D_e) T(r)`` (the environment at the expression
    point, SPEC §5; for a joint-level admittance, ``J Y Jᵀ``)."""
    Ke, De = np.diag([1e3] * 3 + [2.0] * 3), np.diag([5.0] * 3 + [0.5] * 3)
    for ctrl, p, r in _points(kind):
        A = np.asarray(_state_matrix(ctrl, p, jnp.asarray(r), jnp.asarray(Ke), jnp.asarray(De)))
        T = _np_T(r)
        J = np.asarray(p.J)
        lams = [lam for lam in np.linalg.eigvals(A) if abs(lam) >= 1e-6]
        for lam, Y in zip(lams, _Y(ctrl, p, np.array(lams))):
            Y6 = Y if Y.shape == (6, 6) else J @ Y @ J.T
            F = np.eye(6) + Y6 @ (T.T @ (Ke / lam + De) @ T)
            sv = np.linalg.svd(F, compute_uv=False)
            assert sv[-1] <= 1e-7 * sv[0], (kind, lam, sv[-1] / sv[0])


# ------------------------------------------------------------------ every robot model
@pytest.mark.parametrize("model", MODELS)
def test_robot_jacobian_against_finite_differences(model):
    robot = robots.REGISTRY[model].example()
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = rng.uniform(-0.6, 0.6, robot.n) + (0.1 if "prismatic" in robot.active_types else 0.0)
        J = np.asarray(robot.tool_jacobian(jnp.asarray(q)))
        p0, R0 = (np.asarray(x) for x in robot.tool_pose(jnp.asarray(q)))
        h = 1e-6
        for i in range(robot.n):
            dq = np.zeros(robot.n)
            dq[i] = h
            pp, Rp = (np.asarray(x) for x in robot.tool_pose(jnp.asarray(q + dq)))
            pm, Rm = (np.asarray(x) for x in robot.tool_pose(jnp.asarray(q - dq)))
            W = ((Rp - Rm) / (2 * h)) @ R0.T
            np.testing.assert_allclose(J[:3, i], (pp - pm) / (2 * h), atol=1e-8)
            np.testing.assert_allclose(J[3:, i], 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0],
                                                                  W[1, 0] - W[0, 1]]), atol=1e-8)


@pytest.mark.parametrize("model", MODELS)
def test_robot_inertia_and_points(model):
    robot = robots.REGISTRY[model].example()
    assert robot.model == model and robots.lookup(model) is type(robot)
    q = jnp.asarray(np.linspace(0.1, 0.4, robot.n))
    M = np.asarray(robot.inertia(q))
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    assert np.linalg.eigvalsh(0.5 * (M + M.T))[0] > 0
    J_tip = np.asarray(robot.jacobian(q))
    p_tip = np.asarray(robot.expression_point(q, "tip"))
    for point in list(robot.named_points) + robot.line_points(4):
        r = np.asarray(robot.expression_point(q, point)) - p_tip
        np.testing.assert_allclose(np.asarray(robot.jacobian(q, point)), _np_T(r) @ J_tip, atol=1e-12)
        assert isinstance(robot.point_label(point), str)
    assert "tip" in robot.named_points and robot.contact_label()


# ------------------------------------------------------------------ dispatch in one place
def _name_dispatch(path, names):
    """Places in a module that compare a name string, key a table with one or test membership."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    hits = []

    def is_name(node):
        return isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in names

    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            for op, right in zip(node.ops, node.comparators):
                if isinstance(op, (ast.Eq, ast.NotEq, ast.In, ast.NotIn)):
                    sides = [node.left, right]
                    if isinstance(right, (ast.Tuple, ast.List, ast.Set)):
                        sides += list(right.elts)
                    if any(is_name(x) for x in sides):
                        hits.append(f"{path.relative_to(ROOT)}:{node.lineno}")
        elif isinstance(node, ast.Dict) and any(is_name(k) for k in node.keys if k is not None):
            hits.append(f"{path.relative_to(ROOT)}:{node.lineno}")
        elif isinstance(node, ast.Subscript) and is_name(node.slice):
            hits.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return hits


def test_no_module_but_the_registries_dispatches_on_a_name():
    """A variant's own module may use its own name (the ``urdf`` model reads the key
    ``robot.urdf``); no module may use another's."""
    import inspect

    registries = [controllers.REGISTRY, robots.REGISTRY]
    names = set(controllers.REGISTRY) | set(robots.REGISTRY)
    own = {}
    for reg in registries:
        for name in reg:
            own.setdefault(Path(inspect.getfile(reg.lookup(name))).resolve(), set()).add(name)
    allowed = {ROOT / "kdm_sweep" / "controllers" / "__init__.py", ROOT / "kdm_sweep" / "robots" / "__init__.py"}
    hits = [h for p in sorted((ROOT / "kdm_sweep").rglob("*.py")) if p not in allowed
            for h in _name_dispatch(p, names - own.get(p.resolve(), set()))]
    assert hits == []


def test_the_dispatch_check_finds_dispatch(tmp_path):
    p = ROOT / "tests" / "_dispatch_probe.py"
    try:
        p.write_text('if kind == "force":\n    pass\nx = {"mc2e": 1}\ny = k in ("velocity", "a")\nz = R["serial"]\n')
        assert len(_name_dispatch(p, {"force", "mc2e", "velocity", "serial"})) == 4
    finally:
        p.unlink()


def test_variants_are_objects_with_their_own_interface():
    for cls in controllers.REGISTRY.values():
        assert issubclass(cls, Controller) and dataclasses.is_dataclass(cls)
    for cls in robots.REGISTRY.values():
        assert issubclass(cls, robots.Robot) and dataclasses.is_dataclass(cls)


def test_kinds_with_the_same_fields_do_not_share_a_jit_cache_entry():
    """Controllers are pytrees: passed to a jitted function, two kinds with the same (here
    no) fields must get their own traces (a treedef without the class compared equal)."""
    kinds = [controllers.Force(), controllers.Velocity(), controllers.JointTorque()]
    assert len({jax.tree_util.tree_structure(k) for k in kinds}) == 3
    name_len = jax.jit(lambda ctrl, x: x * len(ctrl.name))
    assert [float(name_len(k, 1.0)) for k in kinds] == [len(k.name) for k in kinds]


_pencil_poly = jax.jit(lambda ctrl, p, r, Ke, De: hurwitz.pencil_charpoly(ctrl.pencil(p, r, Ke, De))[0])
_closed_loop_fast = jax.jit(lambda ctrl, p, r, Ke, De: ctrl.closed_loop_fast(p, r, Ke, De))


@pytest.mark.slow  # CI: test_closed_loop_against_numpy_eig runs every kind's pencil path at n = 3
@pytest.mark.parametrize("n", [2, 5])
@pytest.mark.parametrize("kind", KINDS)
def test_pencil_is_the_characteristic_polynomial(kind, n):
    """Every kind's pencil (its LAPACK-free closed loop) has ``det P(λ) / det C_top =
    det(λI - A)`` of its state matrix (``np.poly``), for n = 2 (5: slow; random J, SPD M
    and gains, damped environment); where the fast kernel certifies α it equals NumPy's
    eig to 1e-9 max(1, max|λ|) with the same class. (n = 3 runs in the sweeps and in
    test_closed_loop_against_numpy_eig, n = 5 in tests/test_cluster_accuracy.py.)"""
    rng = np.random.default_rng(5)
    Ke, De = np.diag([3e3] * 3 + [4.0] * 3), np.diag([5.0] * 3 + [0.5] * 3)
    ctrl = controllers.REGISTRY[kind].example(n)
    for _ in range(2):
        J = rng.standard_normal((6, n)) * 0.3
        X = rng.standard_normal((n, n))
        M = X @ X.T / n + 0.5 * np.eye(n)
        kp, ki, b = rng.uniform(0.3, 2.0), rng.uniform(0.5, 3.0), rng.uniform(1.0, 20.0)
        S = _sel("fx,fy,fz,mx,my,mz") if n == 5 or not ctrl.selects else _sel("fx,fz,my")
        p = Point(*(jnp.asarray(x) for x in (J, M, kp * np.eye(n), ki * np.eye(n), b * np.eye(n), S)))
        args = (p, jnp.asarray(0.2 * rng.standard_normal(3)), jnp.asarray(Ke), jnp.asarray(De))
        A = np.asarray(_state_matrix(ctrl, *args))
        c = np.asarray(_pencil_poly(ctrl, *args))[::-1]
        lam = np.linalg.eigvals(A)
        rho = np.abs(lam).max()
        want = np.poly(A)
        got = c / c[0]
        assert len(got) == len(want)
        assert np.max(np.abs(got - want) / rho ** np.arange(len(want))) <= 1e-10, kind
        alpha, cls, ok = (np.asarray(x) for x in _closed_loop_fast(ctrl, *args))
        if ok:
            eps = 1e-9 * max(1.0, rho)
            assert abs(alpha - lam.real.max()) <= eps
            assert int(cls) == (2 if lam.real.max() > eps else (0 if lam.real.max() < -eps else 1))
