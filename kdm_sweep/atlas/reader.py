"""Reading a result file (SPEC §8) for the atlas: :class:`AtlasData`, everything the
pages need, read once through :mod:`kdm_sweep.io.store`, and the helpers that slice
its variables (:func:`take`, :func:`along`) and summarise them (counts, worst
points, landmarks, the stored Prop. 2 confusion matrix). No plotting here."""

from __future__ import annotations

import ast
import hashlib
import tomllib
from pathlib import Path

import numpy as np

from ..numerics import ties
from ..io.store import open_result, read_coord, read_variable
from .style import PASSIVITY_TOL

# the extras' coordinates (kdm_sweep.apps.extras): not sweep axes
_EXTRA_COORDS = ("joint", "gain", "p2_case", "finder_row", "scenario", "model", "time", "sim_joint",
                 "component")
_SWEEP_KINDS = ("joint", "gain", "selection", "contact", "stiffness", "frequency")


class AtlasData:
    """Everything the atlas needs, read once from the HDF5 file: the root ``attrs``,
    the coordinates (``coords``) with their ``units``, ``kinds`` and ``long_names``
    (where the file gives one), the variables of :attr:`VARIABLES` present
    (``vars[name] = (data, mask, dims)``), the active ``joints`` and the stored sweep
    ``toml``. What cannot be read is noted in ``notes``, never raised."""

    VARIABLES = ("passivity_index", "passive", "passivity_omega", "spectral_abscissa", "stability_class",
                 "assumption1", "c1_holds", "prop2_analytic", "prop2_numeric",
                 "nu_worst", "lambda_min_worst", "lambda_max_worst", "worst_config", "worst_gains",
                 "p2_sigma_max", "p2_ratio", "p2_numeric", "p2_analytic",
                 "finder_point", "finder_frame", "finder_selection", "finder_residual", "finder_found",
                 "sim_tau_d", "sim_tau_meas", "sim_q", "sim_w_d", "sim_w_e", "sim_growth_rate",
                 "sim_saturation_time", "sim_max_force", "sim_alpha")

    def __init__(self, path):
        self.path = Path(path)
        self.notes: list[str] = []
        with open_result(path) as f:
            self.attrs = {k: _py(v) for k, v in f.attrs.items()}
            self.coords: dict[str, np.ndarray] = {}
            self.units: dict[str, str] = {}
            self.kinds: dict[str, str] = {}
            self.long_names: dict[str, str] = {}
            for name, d in f.items():
                if _py(d.attrs.get("CLASS", b"")) == "DIMENSION_SCALE":
                    try:
                        self.coords[name] = read_coord(f, name)
                        self.units[name] = str(_py(d.attrs.get("units", "")))
                        self.kinds[name] = str(_py(d.attrs.get("kind", "")))
                        if d.attrs.get("long_name") is not None:
                            self.long_names[name] = str(_py(d.attrs["long_name"]))
                    except Exception as e:  # noqa: BLE001 - report, don't crash
                        self.notes.append(f"coordinate {name} unreadable ({type(e).__name__})")
            self.vars: dict[str, tuple[np.ndarray, np.ndarray, tuple[str, ...]]] = {}
            for name in self.VARIABLES:
                if name not in f:
                    continue
                try:
                    data, mask, dims = read_variable(f, name)
                except Exception as e:  # noqa: BLE001
                    self.notes.append(f"variable {name} unreadable ({type(e).__name__})")
                    continue
                if data.dtype.kind in "OS":
                    data = np.array([x.decode("utf-8", "replace") if isinstance(x, bytes) else str(x)
                                     for x in data.ravel()], dtype=object).reshape(data.shape)
                if name == "stability_class":
                    mask = mask | (data == -1)
                if any(d not in self.coords for d in dims):
                    self.notes.append(f"variable {name}: a dimension has no coordinate")
                    continue
                self.vars[name] = (data, mask, dims)
        joints = [j for j in str(self.attrs.get("joints", "")).split(",") if j]
        if not joints:  # fall back on the coordinates' kind
            joints = [n for n in self.coords if self.kinds.get(n) == "joint"] or [
                n for n in self.coords if n not in ("kp", "ki", "b", "selection", "contact", "stiffness", "omega")
                and n not in _EXTRA_COORDS]
        self.joints = [j for j in joints if j in self.coords]
        try:
            self.toml = tomllib.loads(str(self.attrs.get("sweep", "")))
        except Exception:  # noqa: BLE001
            self.toml = {}

    @property
    def name(self) -> str:
        """The sweep's ``name`` attribute, else the file's stem."""
        return self.attrs.get("name", self.path.stem)

    def size(self, dim):
        return len(self.coords[dim]) if dim in self.coords else 1

    def selections(self):
        if "selection" not in self.coords:
            return ["(no selection axis)"]
        return [str(s) for s in self.coords["selection"]]

    def has(self, *names):
        return all(n in self.vars for n in names)

    def sweep_axes(self):
        """The sweep's own axes (not the extras' coordinates), in file order."""
        out = []
        for n in self.coords:
            k = self.kinds.get(n, "")
            if k in _SWEEP_KINDS or (not k and n not in _EXTRA_COORDS):
                out.append(n)
        return out

    def frozen(self, joint):
        try:
            return float(self.toml["robot"]["frozen"][joint])
        except Exception:  # noqa: BLE001
            return None


def _py(v):
    """An HDF5 attribute value as plain Python (str for bytes, scalars unwrapped)."""
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v[()]
    if isinstance(v, np.generic):
        return v.item()
    return v


def take(res: AtlasData, name: str, keep: list[str], fixed: dict | None = None):
    """``(data, mask)`` of variable ``name`` with axes ``keep`` in that order; every
    other axis at ``fixed.get(dim, 0)``. Axes of ``keep`` absent from it get size 1."""
    data, mask, dims = res.vars[name]
    fixed = fixed or {}
    idx = tuple(slice(None) if d in keep else fixed.get(d, 0) for d in dims)
    sub, m = data[idx], mask[idx]
    kept = [d for d in dims if d in keep]
    for d in keep:
        if d not in kept:
            sub, m, kept = sub[..., None], m[..., None], kept + [d]
    perm = [kept.index(d) for d in keep]
    return np.transpose(sub, perm), np.transpose(m, perm)


def along(res: AtlasData, name: str, dim: str):
    """``(data, mask)`` of ``name`` with axis ``dim`` first (added with size 1 if absent)."""
    data, mask, dims = res.vars[name]
    if dim in dims:
        i = dims.index(dim)
        return np.moveaxis(data, i, 0), np.moveaxis(mask, i, 0)
    return data[None], mask[None]


def counts(res: AtlasData):
    """The cover's counts: ``{"passive": {...}, "stability": {...}}`` over all points of
    the file, each block with its ``total`` (a block is absent where its variable is)."""
    out = {}
    if res.has("passive"):
        d, m, _ = res.vars["passive"]
        out["passive"] = {"passive": int(np.sum((d == 1) & ~m)), "not passive": int(np.sum((d == 0) & ~m)),
                          "undefined (Assumption 1 fails)": int(np.sum(m)), "total": int(d.size)}
    elif res.has("passivity_index"):
        d, m, _ = res.vars["passivity_index"]
        out["passive"] = {"ν ≥ −tol": int(np.sum((d >= -PASSIVITY_TOL) & ~m)),
                          "ν < −tol": int(np.sum((d < -PASSIVITY_TOL) & ~m)),
                          "undefined (Assumption 1 fails)": int(np.sum(m)), "total": int(d.size)}
    if res.has("stability_class"):
        d, m, _ = res.vars["stability_class"]
        out["stability"] = {"stable": int(np.sum((d == 0) & ~m)), "marginal": int(np.sum((d == 1) & ~m)),
                            "unstable": int(np.sum((d == 2) & ~m)),
                            "undefined (Assumption 1 fails)": int(np.sum(m)), "total": int(d.size)}
    return out


def sweep_hash(res: AtlasData):
    """``(sha256 of the stored sweep TOML, note)``; the note compares it with ``sweep_sha256``."""
    text = res.attrs.get("sweep")
    stored = res.attrs.get("sweep_sha256")
    if not isinstance(text, str):
        return (str(stored) if stored else None), "no sweep TOML stored" + ("; stored hash shown" if stored else "")
    h = hashlib.sha256(text.encode("utf-8")).hexdigest()
    if stored is None:
        return h, "of the stored TOML text"
    return h, ("matches the stored sweep_sha256" if str(stored) == h
               else f"DIFFERS from the stored sweep_sha256 {stored}")


def worst_points(res: AtlasData):
    """Per selection: ``(ν_min, {dim: value}, ω or None, flat index)`` of the smallest
    defined passivity index, or None where the selection has no defined point."""
    if not res.has("passivity_index"):
        return None
    data, mask = along(res, "passivity_index", "selection")
    dims = [d for d in res.vars["passivity_index"][2] if d != "selection"]
    om = along(res, "passivity_omega", "selection") if res.has("passivity_omega") else None
    out = []
    for s in range(data.shape[0]):
        v = np.where(mask[s], np.inf, data[s])
        if not np.isfinite(v).any():
            out.append(None)
            continue
        k = np.unravel_index(ties.first_min(v), v.shape)  # ties: the first in C order
        where = {d: float(res.coords[d][k[i]]) for i, d in enumerate(dims)}
        w = float(om[0][s][k]) if om is not None and not om[1][s][k] else None
        out.append((float(np.min(v)), where, w, k))  # the least value; k by the tie rule
    return out


def landmarks(res: AtlasData, xdim: str):
    """The ``landmark_*`` attributes as ``[(name, kind, value)]`` for a map over
    contact × ``xdim``: kind 'h' (contact = value) or 'diag' (contact = x). A string
    value names a joint: the diagonal when it is ``xdim``, else a line at its value."""
    out = []
    for k, v in res.attrs.items():
        if not k.startswith("landmark_"):
            continue
        name = k[len("landmark_"):]
        if isinstance(v, str):
            if v == xdim:
                out.append((name, "diag", v))
            elif v in res.coords:
                out.append((name, "h", float(res.coords[v][0])))
            elif res.frozen(v) is not None:
                out.append((name, "h", res.frozen(v)))
        else:
            try:
                out.append((name, "h", float(v)))
            except (TypeError, ValueError):
                pass
    return out


def model_index(res: AtlasData, name: str):
    """Index of model ``name`` (e.g. ``"linear"``) on the experiments' ``model`` axis, or None."""
    if "model" not in res.coords:
        return None
    m = [str(x) for x in res.coords["model"]]
    return m.index(name) if name in m else None


def confusion_from_attr(s):
    """The ``p2_confusion`` attribute as ``{(numeric, analytic): count}``, or None if unreadable."""
    try:
        d = ast.literal_eval(str(s))
        return {(True, True): int(d["numeric_passive__analytic_passive"]),
                (True, False): int(d["numeric_passive__analytic_not"]),
                (False, True): int(d["numeric_not__analytic_passive"]),
                (False, False): int(d["numeric_not__analytic_not"])}
    except Exception:  # noqa: BLE001
        return None
