"""``urdf``: any robot description (SPEC §2).

The file is parsed with `yourdfpy <https://github.com/clemense/yourdfpy>`_ (maintained,
pure Python, reads the URDF standard into dataclasses with origins already as 4 x 4
matrices; its mesh loading is switched off). The XML is first checked to be well formed
with lxml, because yourdfpy would otherwise recover silently from a broken file.

Kinematics, URDF standard: the child link frame of joint j is
``F_child = F_parent · origin_j · motion_j(q_j)`` with ``origin_j = Trans(xyz) Rz(y) Ry(p) Rx(r)``
and ``motion_j`` a rotation by ``q_j`` about the unit ``axis_j`` (revolute, continuous),
a translation by ``q_j axis_j`` (prismatic) or the identity (fixed). The axis is
normalised. Every joint that is not active is a constant: fixed joints, and movable
joints frozen at ``robot.frozen`` (default 0). They are folded at parse time, so the
chain the sweep differentiates has exactly n motions: ``F_k = F_{k-1} · C_k · motion_k(q_k)``
along the active joints, ``tool = F_n · C_tool``. Frames are relative to ``base_link``.

Inertia: each link's ``<inertial>`` (mass, centre of mass and tensor in the axes of the
inertial ``<origin>``) is lumped into the rigid *segment* it moves with (the links after
the same active joint, parallel-axis theorem), and ``M(q) = Σ_k m_k Jv_kᵀ Jv_k + Jω_kᵀ
R_k I_k R_kᵀ Jω_k`` over segments (the composite sum of ``serial``), plus an optional
``armature`` (reflected rotor inertia, which URDF cannot express) on the diagonal.

Bounds (each refused with one line at ``robot.urdf``, exit 2, before any work): a file of
at most 16 MB (:data:`MAX_URDF_BYTES`; ``KDM_SWEEP_MAX_URDF_BYTES`` sets another), a
regular file (not a directory or a device), no external entity, at most 100,000 links and
100,000 joints, origins (joints' and centres of mass) within ±1e6 m, axes finite and
non-zero, masses in [0, 1e6] kg, inertia entries within ±1e6 kg m², one tree (a joint
that closes a loop is named). Parsing and tree walks are linear in the file's size, and a
message shows a count and the first few names, never all of them.
"""

from __future__ import annotations

import contextlib
import difflib
import gc
import hashlib
import io
import math
import os
import re
import stat
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from ..io import keys as K
from ..physics.kinematics import pose_jacobians
from .base import Robot

__all__ = ["URDF", "UrdfJoint", "UrdfLink", "shipped", "load_description", "max_urdf_bytes", "MAX_URDF_BYTES",
           "MAX_URDF_BYTES_ENV", "MAX_LINKS", "MAX_JOINTS_IN_FILE", "MAX_LENGTH", "MAX_MASS", "MAX_INERTIA"]

MOVABLE = ("revolute", "continuous", "prismatic")
SUPPORTED = MOVABLE + ("fixed",)
DESCRIPTIONS = "descriptions"  # package folder of the shipped robot files

MAX_URDF_BYTES = 16_000_000  # 16 MB: a 100,000-link file is about 14 MB
MAX_URDF_BYTES_ENV = "KDM_SWEEP_MAX_URDF_BYTES"
MAX_LINKS = 100_000  # <link> elements in a file
MAX_JOINTS_IN_FILE = 100_000  # <joint> elements in a file
MAX_LENGTH = 1e6  # m: largest |x| of an origin (a joint's or a centre of mass's)
MAX_MASS = 1e6  # kg
MAX_INERTIA = 1e6  # kg m²: largest |entry| of a link's inertia tensor
SHOWN_CHARS = 60  # longest name echoed in a message
SHOWN_PATH_CHARS = 120  # longest path echoed in a message (its end)
SHOWN_NAMES = 5  # names listed in a message, then "…"
INERTIA_ATTRS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


@dataclass(frozen=True)
class UrdfJoint:
    """A joint of the file: ``origin`` (4 x 4, row-major tuple), unit ``axis``."""

    name: str
    type: str
    parent: str
    child: str
    origin: tuple[float, ...]
    axis: tuple[float, float, float]
    mimic: str = ""  # the joint it mimics (not supported in the swept subtree)


@dataclass(frozen=True)
class UrdfLink:
    """A link's ``<inertial>``: mass, pose of the centre of mass (4 x 4, row-major) and
    the inertia tensor about it in that pose's axes (3 x 3, row-major)."""

    name: str
    mass: float = 0.0
    origin: tuple[float, ...] = tuple(np.eye(4).ravel())
    inertia: tuple[float, ...] = (0.0,) * 9


def shipped() -> dict[str, Path]:
    """The robot descriptions shipped with kdm_sweep, by name (file stem)."""
    root = resources.files("kdm_sweep.robots") / DESCRIPTIONS
    return {Path(str(p)).stem: Path(str(p)) for p in root.iterdir() if str(p).endswith(".urdf")}


# ---- messages: one short line, whatever the file holds -------------------------

def _shown(v, width=SHOWN_CHARS) -> str:
    """``v`` for a message: at most ``width`` characters, control characters escaped, so
    that a 10 MB name or one with a newline still gives one short line."""
    s = str(v)
    cut = len(s) > width
    s = "".join(c if c.isprintable() else repr(c)[1:-1] for c in s[:width])
    return f"{s}... ({len(str(v)):,} characters)" if cut else s


def _where(p) -> str:
    """A path for a message: its last :data:`SHOWN_PATH_CHARS` characters (the file name is
    at the end), control characters escaped."""
    s = str(p)
    s = s if len(s) <= SHOWN_PATH_CHARS else "…" + s[-(SHOWN_PATH_CHARS - 1):]
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)


def _q(name) -> str:
    """A name quoted for a message (:func:`_shown`)."""
    return f"'{_shown(name)}'"


def _few(names, count=None) -> str:
    """The first :data:`SHOWN_NAMES` of ``names``, then "…" if there are more (``count``:
    their number, when ``names`` is an iterator)."""
    names = list(names) if count is None else names
    count = len(names) if count is None else count
    head = [_shown(n) for _, n in zip(range(SHOWN_NAMES), names)]
    return ", ".join(head) + (", …" if count > SHOWN_NAMES else "")


def _g(x) -> str:
    """A number for a message: 6 significant digits, exponent without '+' or zeros (``1e300``)."""
    return re.sub(r"e\+?(-?)0*(\d)", r"e\1\2", f"{x:.6g}")


def _choice(v, path, choices, what):
    """``v`` must be one of ``choices`` (a list in file order): the message shows a hint and
    the first few choices with their count, never all 100,000 link names (``K.string``'s
    list would)."""
    if not isinstance(v, str) or len(choices) <= SHOWN_NAMES:
        return K.string(v, path, choices)
    if v in set(choices):
        return v
    hint = ""
    if len(v) <= 200 and len(choices) <= 10_000:  # difflib is slow on long words and long lists
        near = difflib.get_close_matches(v, choices, n=1)
        hint = f" (did you mean {_q(near[0])}?)" if near else ""
    raise K.ConfigError(path, f"unknown value {_q(v)}{hint}; choose from {_few(choices)} "
                        f"({len(choices):,} {what})")


# ---- reading the file ------------------------------------------------------------

def max_urdf_bytes() -> int:
    """The URDF size limit: ``KDM_SWEEP_MAX_URDF_BYTES`` (a finite positive number of bytes,
    e.g. ``64e6``) or :data:`MAX_URDF_BYTES`; ``ConfigError`` naming the variable otherwise."""
    raw = os.environ.get(MAX_URDF_BYTES_ENV, "").strip()
    if not raw:
        return MAX_URDF_BYTES
    try:
        v = float(raw)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v >= 1):
        raise K.ConfigError(MAX_URDF_BYTES_ENV, f"must be a finite number of bytes >= 1 "
                            f"(e.g. 64e6), got '{_shown(raw)}'")
    return int(v)


def _kind(mode) -> str:
    """What a non-regular file is, for a message."""
    for test, word in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a named pipe"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return word
    return "not a regular file"


def _not_regular(p, mode) -> K.ConfigError:
    kind = _kind(mode)
    what = "is a directory, not a URDF file" if kind == "a directory" else f"is not a regular file ({kind})"
    return K.ConfigError("robot.urdf", f"{_where(p)} {what}")


def _resolve(name: str, source_dir) -> Path:
    """The file ``robot.urdf`` names: a path (relative to the sweep file's folder), else a
    shipped robot; a directory or a device is named as such, not "not found"."""
    p = Path(name).expanduser()
    if not p.is_absolute():
        p = Path(source_dir or ".") / p
    try:
        mode = p.stat().st_mode
    except (FileNotFoundError, NotADirectoryError, ValueError):
        mode = None
    except OSError as e:
        raise K.ConfigError("robot.urdf", f"cannot read {_where(p)}: {e.strerror or e}") from None
    if mode is not None and stat.S_ISREG(mode):
        return p
    ships = shipped()
    stem = name[:-5] if name.endswith(".urdf") else name
    if "/" not in name and stem in ships:
        return ships[stem]
    if mode is not None:
        raise _not_regular(p, mode)
    raise K.ConfigError("robot.urdf", f"file not found: {_where(p)} (shipped robots: {', '.join(sorted(ships))})")


def _read(path: Path) -> bytes:
    """The bytes of a regular file of at most :func:`max_urdf_bytes` (checked before reading,
    and again while reading, in case the file grows)."""
    limit = max_urdf_bytes()
    where = _shown(path.name)

    def too_big(size=None):  # size None: it grew past the limit while being read
        size = "" if size is None else f" {size:,} bytes,"
        return K.ConfigError("robot.urdf", f"{where} is{size} over the {limit:,}-byte limit for URDF files "
                             f"(set {MAX_URDF_BYTES_ENV} to raise it)")

    try:
        mode = os.stat(path).st_mode  # before open(): opening a named pipe would block
        if not stat.S_ISREG(mode):
            raise _not_regular(path, mode)
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size > limit:
                raise too_big(size)
            chunks, got = [], 0  # in pieces: read(limit + 1) would allocate the whole limit
            while got <= limit:
                chunk = f.read(min(1 << 20, limit + 1 - got))
                if not chunk:
                    break
                chunks.append(chunk)
                got += len(chunk)
            data = b"".join(chunks)
    except OSError as e:
        raise K.ConfigError("robot.urdf", f"cannot read {_where(path)}: {e.strerror or e}") from None
    if len(data) > limit:
        raise too_big()
    return data


def _xml(data: bytes, where: str):
    """The root element of well-formed XML with no external entity.

    A first parse resolves no entity and loads no DTD, so that declared external entities
    (``<!ENTITY c SYSTEM "file:...">``, parameter entities too) are named as such; a
    second, lxml's default, expands the internal ones under libxml2's amplification limit
    (billion laughs) and catches what yourdfpy would silently recover from. Nothing is
    fetched: no network, no DTD."""
    from lxml import etree

    quiet = dict(resolve_entities=False, load_dtd=False, no_network=True)
    error = None
    try:
        root = etree.fromstring(data, etree.XMLParser(**quiet))
    except etree.XMLSyntaxError as e:
        error = e
        try:  # for its DTD only
            root = etree.fromstring(data, etree.XMLParser(recover=True, **quiet))
        except etree.XMLSyntaxError:  # pragma: no cover - recover mode rarely gives up
            root = None
    dtd = root.getroottree().docinfo.internalDTD if root is not None else None
    external = [e for e in dtd.iterentities() if e.system_url] if dtd is not None else []
    if external:
        e = external[0]
        raise K.ConfigError("robot.urdf", f"{where}: external entities are not allowed (entity {_q(e.name)} "
                            f"refers to {_q(e.system_url)})")
    if error is None and (dtd is None or next(dtd.iterentities(), None) is None):
        return root  # no entity declared: the second parse would give the same tree
    try:
        if error is not None:
            raise error
        return etree.fromstring(data, etree.XMLParser(no_network=True, load_dtd=False))
    except etree.XMLSyntaxError as e:
        raise K.ConfigError("robot.urdf", f"{where}: malformed XML: {_shown(e, 200)}") from None


def _check_counts(root, where):
    """At most :data:`MAX_LINKS` links and :data:`MAX_JOINTS_IN_FILE` joints, counted in
    the XML tree before yourdfpy builds an object for each."""
    for tag, limit in (("link", MAX_LINKS), ("joint", MAX_JOINTS_IN_FILE)):
        n = sum(1 for _ in root.iterchildren(tag))
        if n > limit:
            raise K.ConfigError("robot.urdf", f"{where}: {n:,} <{tag}> elements, over the limit of {limit:,}")


def _diagnose(root) -> str | None:
    """The first structural fault yourdfpy chokes on, worded for a user (it raises bare
    KeyError/AttributeError/ValueError); None if none is found."""
    if root.tag != "robot":
        return f"the root element is <{_shown(root.tag)}>, not <robot>"
    if root.get("name") is None:
        return "<robot> has no 'name' attribute"
    for tag, required in (("link", ()), ("joint", ("parent", "child"))):
        for i, el in enumerate(root.iterchildren(tag)):
            name = el.get("name")
            if name is None:
                return f"<{tag}> number {i + 1} has no 'name' attribute"
            if tag == "joint" and el.get("type") is None:
                return f"joint {_q(name)} has no 'type' attribute"
            for sub in required:
                s = el.find(sub)
                if s is None or s.get("link") is None:
                    return f"joint {_q(name)} has no <{sub} link=\"...\"/>"
            for sub in el.iter("origin", "axis"):
                for attr in ("xyz", "rpy"):
                    if sub.get(attr) is not None and _numbers(sub.get(attr)) is None:
                        return f"{tag} {_q(name)}: <{sub.tag} {attr}=\"{_shown(sub.get(attr))}\"> must be 3 numbers"
            for sub, attrs in (("mass", ("value",)), ("inertia", INERTIA_ATTRS)):
                bad = _not_a_number(el.find(f"inertial/{sub}"), attrs)
                if bad:
                    return f"{tag} {_q(name)}: {bad}"
    return None


def _not_a_number(el, attrs) -> str | None:
    """``<tag attr="...">`` for the first of ``attrs`` of ``el`` that is not a number."""
    for attr in attrs if el is not None else ():
        v = el.get(attr)
        if v is not None and _numbers(v, 1) is None:
            return f"<{el.tag} {attr}=\"{_shown(v)}\"> must be a number"
    return None


def _numbers(text, n=3):
    """``n`` floats from a space-separated attribute, or None."""
    try:
        v = [float(x) for x in text.split()]
    except ValueError:
        return None
    return v if len(v) == n else None


def _attr(root, tag, i, path, attr=None, default=""):
    """The text of attribute ``attr`` of the element at ``path`` under the ``i``-th ``tag``
    (for a message: what the user wrote, not what NumPy made of it); the element itself
    when ``attr`` is None."""
    el = root.findall(tag)[i].find(path)
    if attr is None:
        return el
    return _shown(default if el is None else el.get(attr, default))


def load_description(path: Path) -> tuple[str, tuple[UrdfJoint, ...], tuple[UrdfLink, ...]]:
    """(file text, joints, links) of a URDF file; ``ConfigError`` at ``robot.urdf`` when it is
    too large, not well-formed XML, has external entities, not a URDF, names unknown links,
    has more than :data:`MAX_LINKS` links or :data:`MAX_JOINTS_IN_FILE` joints, an origin
    beyond :data:`MAX_LENGTH`, a zero or non-finite axis, or a mass or inertia out of range."""
    import yourdfpy

    where = _shown(path.name)
    data = _read(path)
    root = _xml(data, where)
    _check_counts(root, where)
    text = data.decode("utf-8", errors="replace")  # for the digest and provenance only
    with np.errstate(all="ignore"), warnings.catch_warnings():  # non-finite values are refused below
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            desc = yourdfpy.URDF.load(io.BytesIO(data), build_scene_graph=False, load_meshes=False,
                                      build_collision_scene_graph=False, load_collision_meshes=False).robot
        except Exception as e:  # yourdfpy raises bare ValueError/TypeError/KeyError on bad attributes
            why = _diagnose(root) or f"{type(e).__name__}: {_shown(e, 200)}"
            raise K.ConfigError("robot.urdf", f"{where}: not a valid URDF: {why}") from None
    if not desc.links:
        raise K.ConfigError("robot.urdf", f"{where}: no <link> in the file")
    links, names = [], set()
    for i, link in enumerate(desc.links):
        if link.name in names:
            raise K.ConfigError("robot.urdf", f"{where}: link {_q(link.name)} is defined twice")
        names.add(link.name)
        links.append(_link(link, where, lambda *a, i=i: _attr(root, "link", i, *a)))
    children, joint_names = set(), set()
    for j in desc.joints:
        for end in (j.parent, j.child):
            if end not in names:
                raise K.ConfigError("robot.urdf", f"{where}: joint {_q(j.name)} names an unknown link {_q(end)}")
        if j.child in children:
            raise K.ConfigError("robot.urdf", f"{where}: link {_q(j.child)} is the child of two joints")
        children.add(j.child)
        if j.name in joint_names:
            raise K.ConfigError("robot.urdf", f"{where}: two joints share a name: {_q(j.name)}")
        joint_names.add(j.name)
    origins, axes = _joint_values(desc.joints, where, root)
    joints = tuple(UrdfJoint(j.name, j.type, j.parent, j.child, tuple(o), tuple(a),
                             "" if j.mimic is None else str(j.mimic.joint))
                   for j, o, a in zip(desc.joints, origins.reshape(-1, 16).tolist(), axes.tolist()))
    return text, joints, tuple(links)


def _joint_values(joints, where, root):
    """(origins (N, 4, 4), unit axes (N, 3)) of the joints, checked in one pass of NumPy:
    origin translations finite and within ±:data:`MAX_LENGTH`, rotations finite, axes of 3
    finite numbers and non-zero for a movable joint (a fixed joint's axis is unused)."""
    n = len(joints)
    O = np.empty((n, 4, 4))
    A = np.empty((n, 3))
    for i, j in enumerate(joints):
        O[i] = np.eye(4) if j.origin is None else j.origin
        a = np.asarray((1.0, 0.0, 0.0) if j.axis is None else j.axis, dtype=float)
        if a.shape != (3,):
            raise K.ConfigError("robot.urdf", f"{where}: joint {_q(j.name)}: axis xyz="
                                f"\"{_attr(root, 'joint', i, 'axis', 'xyz', '')}\" must be 3 numbers")
        A[i] = a
    if n == 0:
        return O, A
    t, R = O[:, :3, 3], O[:, :3, :3]
    movable = np.isin([j.type for j in joints], MOVABLE)
    with np.errstate(all="ignore"):
        scale = np.abs(A).max(axis=1, keepdims=True)
        bad = {"xyz nf": ~np.isfinite(t).all(axis=1), "xyz big": (np.abs(t) > MAX_LENGTH).any(axis=1),
               "rpy": ~np.isfinite(R).all(axis=(1, 2)), "axis nf": ~np.isfinite(A).all(axis=1),
               "axis 0": (scale[:, 0] == 0) & movable}
    anything = np.logical_or.reduce(list(bad.values()))
    if anything.any():
        i = int(np.flatnonzero(anything)[0])
        name = _q(joints[i].name)
        xyz = _attr(root, "joint", i, "origin", "xyz", "0 0 0")
        if bad["xyz nf"][i]:
            why = f"origin xyz=\"{xyz}\" must be finite"
        elif bad["xyz big"][i]:
            why = f"origin xyz=\"{xyz}\" is out of range: each |x| must be <= {_g(MAX_LENGTH)} m"
        elif bad["rpy"][i]:
            why = f"origin rpy=\"{_attr(root, 'joint', i, 'origin', 'rpy', '0 0 0')}\" must be finite"
        elif bad["axis nf"][i]:
            why = f"axis xyz=\"{_attr(root, 'joint', i, 'axis', 'xyz', '1 0 0')}\" must be finite"
        else:
            why = f"axis xyz=\"{_attr(root, 'joint', i, 'axis', 'xyz', '1 0 0')}\" is zero: a {joints[i].type} " \
                  "joint needs a direction"
        raise K.ConfigError("robot.urdf", f"{where}: joint {name}: {why}")
    with np.errstate(all="ignore"):  # scaled first: a huge or tiny axis normalises without overflow
        unit = np.where(scale > 0, A / np.where(scale > 0, scale, 1.0), 0.0)
        norm = np.linalg.norm(unit, axis=1, keepdims=True)
        unit = np.where(norm > 0, unit / np.where(norm > 0, norm, 1.0), 0.0)
        for i in np.flatnonzero(movable):  # a / |a| as before, to the bit, unless |a| over- or underflows
            n_i = np.linalg.norm(A[i])
            if math.isfinite(n_i) and n_i > 0:
                unit[i] = A[i] / n_i
    return O, unit


def _link(link, where, raw) -> UrdfLink:
    """A link's inertial values, refused when out of range: mass in [0, :data:`MAX_MASS`],
    inertia entries finite with |I_ij| <= :data:`MAX_INERTIA` and SPD (when there is any
    mass or inertia), the centre of mass within ±:data:`MAX_LENGTH`. ``raw(path, attr,
    default)`` gives the attribute text under the link's element for a message (the element
    itself without ``attr``)."""
    inert = link.inertial
    if inert is None:
        return UrdfLink(link.name)
    name = _q(link.name)
    m = float(inert.mass or 0.0)  # yourdfpy made it a float (or raised, see _diagnose)
    try:
        I = np.zeros((3, 3)) if inert.inertia is None else np.asarray(inert.inertia, dtype=float)
    except (TypeError, ValueError):
        why = _not_a_number(raw("inertial/inertia"), INERTIA_ATTRS)
        raise K.ConfigError("robot.urdf", f"{where}: link {name}: {why}") from None
    origin = np.eye(4) if inert.origin is None else np.asarray(inert.origin, dtype=float)
    if not math.isfinite(m) or m < 0 or m > MAX_MASS:
        raise K.ConfigError("robot.urdf", f"{where}: link {name}: mass {_g(m)} kg is out of range: it must be "
                            f"finite, >= 0 and <= {_g(MAX_MASS)} kg")
    if not np.all(np.isfinite(I)) or np.any(np.abs(I) > MAX_INERTIA):
        worst = I.ravel()[int(np.argmax(np.where(np.isfinite(I), np.abs(I), np.inf).ravel()))]
        raise K.ConfigError("robot.urdf", f"{where}: link {name}: inertia entry {_g(worst)} is out of range: "
                            f"each must be finite with |I| <= {_g(MAX_INERTIA)} kg m²")
    t = origin[:3, 3]
    if not np.all(np.isfinite(origin)) or np.any(np.abs(t) > MAX_LENGTH):
        xyz, rpy = raw("inertial/origin", "xyz", "0 0 0"), raw("inertial/origin", "rpy", "0 0 0")
        raise K.ConfigError("robot.urdf", f"{where}: link {name}: inertial origin xyz=\"{xyz}\" rpy=\"{rpy}\" is "
                            f"out of range: it must be finite with each |x| <= {_g(MAX_LENGTH)} m")
    if m > 0 or np.any(I):
        lam = np.linalg.eigvalsh(0.5 * (I + I.T))
        if lam[0] <= 0 or not np.allclose(I, I.T, rtol=1e-12, atol=0.0):
            raise K.ConfigError("robot.urdf", f"{where}: link {name}: inertia is not symmetric positive "
                                f"definite (eigenvalues {', '.join(f'{x:.3g}' for x in lam)})")
    return UrdfLink(link.name, m, tuple(origin.ravel()), tuple(I.ravel()))


def _tree(joints, links, where, kids) -> str:
    """The root of the kinematic tree, checked in linear time (``kids``: :func:`_children`):
    a joint that closes a loop is named (with the loop), and several roots are counted with
    the first few shown."""
    parent_of = {j.child: j for j in joints}  # a link is the child of at most one joint (checked)
    roots = [lk.name for lk in links if lk.name not in parent_of]
    reached, stack = set(roots), list(roots)
    while stack:
        for j in kids.get(stack.pop(), ()):
            reached.add(j.child)
            stack.append(j.child)
    if len(reached) < len(links):  # every unreached link hangs below a loop (in-degree <= 1)
        order = {j.name: k for k, j in enumerate(joints)}
        up, seen = next(lk.name for lk in links if lk.name not in reached), set()
        while up not in seen:
            seen.add(up)
            up = parent_of[up].parent
        loop, link = [], up
        while True:
            loop.append(parent_of[link])
            link = loop[-1].parent
            if link == up:
                break
        loop.sort(key=lambda j: order[j.name])
        raise K.ConfigError("robot.urdf", f"{where}: joint {_q(loop[-1].name)} closes a loop "
                            f"({len(loop):,} joints: {_few(j.name for j in loop)}); the links must form a tree")
    if len(roots) != 1:
        raise K.ConfigError("robot.urdf", f"{where}: {len(roots):,} links have no parent joint (roots): "
                            f"{_few(roots)}; the links must form one tree")
    return roots[0]


def _children(joints) -> dict[str, list[UrdfJoint]]:
    """Joints by parent link, in file order: one pass, so that walking the tree is linear."""
    kids: dict[str, list[UrdfJoint]] = {}
    for j in joints:
        kids.setdefault(j.parent, []).append(j)
    return kids


@contextlib.contextmanager
def _no_gc():
    """Pause Python's cyclic garbage collector while a file becomes objects: the parse makes
    no cycles, and on a 100,000-link file the collector's rescans of the growing heap took
    about a quarter of the time."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _motion(joint_type: str, axis, q, xp=jnp):
    """``motion_j(q)`` as (R, t), None for identity parts: Rodrigues ``R = I + sin q [a]x +
    (1 − cos q) [a]x²`` about the unit ``axis`` (revolute, continuous), ``t = q a``
    (prismatic). ``xp``: jax.numpy in the chain, numpy for the constants of frozen joints."""
    a = np.asarray(axis, dtype=float)
    if joint_type == "prismatic":
        return None, q * a
    if joint_type not in ("revolute", "continuous"):
        return None, None
    Kx = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + xp.sin(q) * Kx + (1.0 - xp.cos(q)) * (Kx @ Kx), None


def _constant_motion(joint_type, axis, q) -> np.ndarray:
    """4 x 4 of ``motion_j(q)`` for a joint held at ``q`` (fixed or frozen)."""
    R, t = _motion(joint_type, axis, float(q), np)
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


@dataclass(frozen=True)
class URDF(Robot):
    """A robot described by a URDF file (SPEC §2); see the module docstring for the equations.

    Point "tip" = origin of ``tool_link``; frame "tool" = its axes; frame "base" = the axes
    of ``base_link``. Contact coordinate = signed distance along the tool link's z axis from
    its origin; ``{distance_from_tip = d}`` is ``tip − d z``; ``{link = "name"}`` is that
    link's origin. ``armature``: reflected rotor inertia per joint name, added to M's diagonal.
    """

    file: str = ""
    tool_link: str = ""
    base_link: str = ""
    joints: tuple[UrdfJoint, ...] = ()
    links: tuple[UrdfLink, ...] = ()
    armature: tuple[tuple[str, float], ...] = ()
    digest: str = ""  # sha256 of the file text: part of the sweep's identity (resume, Dask)

    _chain: Any = field(default=None, init=False, compare=False, repr=False)

    model = "urdf"
    table_keys = ("urdf", "tool_link", "base_link")
    inertia_keys = ("armature",)
    joints_required = True

    # ---- parsing ------------------------------------------------------
    @classmethod
    def _parse_structure(cls, table, source_dir):
        for key in ("urdf", "tool_link"):
            if key not in table:
                raise K.ConfigError(f"robot.{key}", "missing required key")
        path = _resolve(K.string(table["urdf"], "robot.urdf"), source_dir)
        text, joints, links = load_description(path)
        link_names = [lk.name for lk in links]
        kids = _children(joints)
        root = _tree(joints, links, _shown(path.name), kids)
        parent_of = {j.child: j for j in joints}
        base = _choice(table.get("base_link", root), "robot.base_link", link_names, "links")
        tool = _choice(table["tool_link"], "robot.tool_link", link_names, "links")
        up = tool
        while up != base:
            if up not in parent_of:
                raise K.ConfigError("robot.tool_link", f"link {_q(tool)} is not reached from base_link {_q(base)} "
                                    f"(its chain starts at the root {_q(up)})")
            up = parent_of[up].parent
        sub = cls._subtree(joints, base, kids)
        for j in sub:
            if j.type not in SUPPORTED:
                raise K.ConfigError("robot.urdf", f"{_shown(path.name)}: joint {_q(j.name)} has type {_q(j.type)}; "
                                    f"supported: {', '.join(SUPPORTED)}")
            if j.mimic:
                raise K.ConfigError("robot.urdf", f"{_shown(path.name)}: joint {_q(j.name)} mimics {_q(j.mimic)}; "
                                    "mimic joints are not supported (freeze or remove it)")
        names = tuple(j.name for j in sub if j.type in MOVABLE)
        joints_t = table.get("joints")
        if isinstance(joints_t, list) and len(names) > SHOWN_NAMES:  # before K.string lists every joint
            for i, name in enumerate(joints_t):
                if isinstance(name, str):
                    _choice(name, f"robot.joints[{i}]", list(names), "movable joints")
        kw = dict(file=str(path), tool_link=tool, base_link=base, joints=joints, links=links,
                  digest=hashlib.sha256(text.encode()).hexdigest())
        return kw, names

    @classmethod
    def _check_joints(cls, kw, joints):
        path = {j.name for j in cls._path(kw["joints"], kw["base_link"], kw["tool_link"])}
        for i, name in enumerate(joints):
            if name not in path:
                raise K.ConfigError(f"robot.joints[{i}]", f"joint '{name}' is not on the chain from base_link "
                                    f"'{kw['base_link']}' to tool_link '{kw['tool_link']}'")

    def _check_mass(self):
        """Every active joint must move some mass or inertia, or have an armature: else a
        row of M(q) vanishes (``ConfigError`` at ``robot.joints[i]``)."""
        if self.inertia_constant is not None:
            return
        arm = dict(self.armature)
        moved = [b is not None for b in self._chain["bodies"]]
        for k, (_, _, _, i) in enumerate(self._chain["steps"]):
            if not any(moved[k:]) and not arm.get(self.active[i], 0.0) > 0:
                raise K.ConfigError(f"robot.joints[{i}]", f"joint '{self.active[i]}' moves no link with mass or "
                                    "inertia and has no armature: M(q) would be singular")

    @classmethod
    def _parse_body(cls, table, inertia, kw):
        arm = K.check_keys(inertia.get("armature", {}), "robot.inertia.armature",
                           [j.name for j in kw["joints"] if j.type in MOVABLE])
        return {"armature": tuple((k, K.number(v, f"robot.inertia.armature.{k}", nonneg=True))
                                  for k, v in arm.items())}

    @classmethod
    def from_table(cls, table, source_dir=None):
        with _no_gc():
            robot = super().from_table(table, source_dir)
        robot._check_mass()
        return robot

    @staticmethod
    def _subtree(joints, base, kids=None):
        """Joints below ``base`` (depth first, file order among siblings; linear time;
        ``kids``: :func:`_children` of ``joints``, if already made)."""
        by_parent = _children(joints) if kids is None else kids
        out, stack = [], [base]
        while stack:
            kids = by_parent.get(stack.pop(), ())
            out.extend(kids)
            stack.extend(j.child for j in reversed(kids))
        return out

    @staticmethod
    def _path(joints, base, tool):
        parent_of = {j.child: j for j in joints}
        path, up = [], tool
        while up != base:
            path.append(parent_of[up])
            up = path[-1].parent
        return path[::-1]

    @classmethod
    def example(cls):
        """The shipped youBot arm, five joints, tool = arm_link_5."""
        return cls.from_table({"model": "urdf", "urdf": "youbot_arm", "tool_link": "arm_link_5",
                               "joints": [f"arm_joint_{i}" for i in range(1, 6)]})

    # ---- the folded chain -------------------------------------------------
    def __post_init__(self):
        sub = self._subtree(self.joints, self.base_link)
        object.__setattr__(self, "joint_names", tuple(j.name for j in sub if j.type in MOVABLE))
        object.__setattr__(self, "joint_types", tuple("prismatic" if j.type == "prismatic" else "revolute"
                                                      for j in sub if j.type in MOVABLE))
        if self.active and all(a in self.joint_names for a in self.active):
            object.__setattr__(self, "_chain", self._fold(sub))

    def _fold(self, sub):
        """Segments of the chain: ``steps[k] = (C_k, type, axis, index in q)`` in path order,
        the tool transform, each segment's lumped (mass, com, inertia about com) in its
        frame, and every link's (segment, constant transform) for ``{link = ...}``."""
        frozen = dict(self.frozen)
        active = {a: i for i, a in enumerate(self.active)}
        place = {self.base_link: (-1, np.eye(4))}  # link -> (segment, F_segment^-1 F_link)
        steps = []
        for j in sub:  # parents come before children
            seg, T = place[j.parent]
            T = T @ np.asarray(j.origin).reshape(4, 4)
            if j.name in active:
                steps.append((seg, T, j.type, np.asarray(j.axis), active[j.name]))
                place[j.child] = (len(steps) - 1, np.eye(4))
            elif j.type == "fixed":
                place[j.child] = (seg, T)
            else:
                place[j.child] = (seg, T @ _constant_motion(j.type, j.axis, frozen.get(j.name, 0.0)))
        for k, st in enumerate(steps):
            if st[0] != k - 1:  # pragma: no cover - guaranteed by _check_joints
                raise ValueError("active joints must lie on the chain from base_link to tool_link")
        by_name = {lk.name: lk for lk in self.links}
        members = [[] for _ in steps]  # each segment's links with mass or inertia, in one pass
        for name, (s, T) in place.items():
            if s >= 0 and (by_name[name].mass > 0 or any(by_name[name].inertia)):
                members[s].append((by_name[name], T))
        bodies = [_lump(m) for m in members]
        tool_seg, tool_T = place[self.tool_link]
        return dict(steps=[st[1:] for st in steps], tool=tool_T, bodies=bodies, place=place, tool_seg=tool_seg)

    def _frames(self, q):
        """``F_k`` of the segments as (R_k, p_k), base_link axes."""
        R, p = jnp.eye(3, dtype=q.dtype), jnp.zeros(3, dtype=q.dtype)
        out = []
        for C, jtype, axis, i in self._chain["steps"]:
            p = p + R @ C[:3, 3]
            R = R @ C[:3, :3]
            Rm, tm = _motion(jtype, axis, q[i])
            if tm is not None:
                p = p + R @ tm
            else:
                R = R @ Rm
            out.append((R, p))
        return out

    def _link_pose(self, q, seg, T):
        R, p = self._frames(q)[seg] if seg >= 0 else (jnp.eye(3, dtype=q.dtype), jnp.zeros(3, dtype=q.dtype))
        return p + R @ T[:3, 3], R @ T[:3, :3]

    def tool_pose(self, q):
        return self._link_pose(q, self._chain["tool_seg"], self._chain["tool"])

    def tool_jacobian(self, q):
        """6 x n twist Jacobian at the tool point, base axes: forward-mode autodiff of the
        folded chain (one trace)."""
        Jv, Jw, _ = pose_jacobians(lambda x: tuple(a[None] for a in self.tool_pose(x)), q)
        return jnp.concatenate([Jv[0], Jw[0]], axis=0)

    def _tool_pose_full(self, qf):
        idx = np.array([self.joint_names.index(a) for a in self.active], dtype=int)
        return self.tool_pose(qf[idx])

    def line_direction(self, q):
        return self.tool_pose(q)[1][:, 2]

    def contact_point(self, q, c):
        p, R = self.tool_pose(q)
        return p + c * R[:, 2]

    # ---- points ------------------------------------------------------
    def parse_point(self, point, path="expression.point"):
        if isinstance(point, dict) and "link" in point:
            K.check_keys(point, path, ("link",), ("link",))
            return "link:" + _choice(point["link"], f"{path}.link", list(self._chain["place"]), "links")
        return super().parse_point(point, path)

    def _named_point(self, q, name):
        seg, T = self._chain["place"][name.removeprefix("link:")]
        return self._link_pose(q, seg, T)[0]

    # ---- dynamics -----------------------------------------------------
    def _inertia_model(self, q):
        bodies = [(k, b) for k, b in enumerate(self._chain["bodies"]) if b is not None]
        arm = dict(self.armature)
        M = jnp.diag(jnp.asarray([arm.get(a, 0.0) for a in self.active], dtype=q.dtype))
        if not bodies:
            return M

        def poses(x):  # centres of mass and axes of the segments, one trace of the chain
            frames = self._frames(x)
            P = jnp.stack([frames[k][1] + frames[k][0] @ b[1] for k, b in bodies])
            return P, jnp.stack([frames[k][0] for k, _ in bodies])

        Jv, Jw, R = pose_jacobians(poses, q)
        m = jnp.asarray([b[0] for _, b in bodies], dtype=q.dtype)
        I_w = jnp.einsum("bij,bjk,blk->bil", R, jnp.asarray(np.stack([b[2] for _, b in bodies]), dtype=q.dtype), R)
        return M + jnp.einsum("b,bin,bim->nm", m, Jv, Jv) + jnp.einsum("bin,bij,bjm->nm", Jw, I_w, Jw)

    def fingerprint(self) -> str:
        return self.digest

    # ---- finder and atlas ----------------------------------------------
    def landmarks(self):
        return {self.tool_link: 0.0}

    def contact_label(self):
        return f"signed distance along the z axis of {self.tool_link}"

    def reach(self) -> float:
        """Σ ‖origin translation‖ over the joints from base to tool (1 m if that is 0): the
        half-length of the finder's line."""
        path = self._path(self.joints, self.base_link, self.tool_link)
        reach = sum(float(np.linalg.norm(np.asarray(j.origin).reshape(4, 4)[:3, 3])) for j in path)
        return reach if reach > 0 else 1.0

    def line_points(self, n_line):
        reach = self.reach()
        return [float(d) for d in np.linspace(-reach, reach, max(int(n_line), 2)) if abs(d) > 1e-15]


def _lump(members):
    """(mass, com, inertia about com) of rigid links in one frame: ``I = Σ R I_l Rᵀ +
    m_l (|r|² I − r rᵀ)``, r = com_l − com (parallel axes); None when massless."""
    if not members:
        return None
    ms, cs, Is = [], [], []
    for link, T in members:
        G = T @ np.asarray(link.origin).reshape(4, 4)
        ms.append(link.mass)
        cs.append(G[:3, 3])
        Is.append(G[:3, :3] @ np.asarray(link.inertia).reshape(3, 3) @ G[:3, :3].T)
    m = float(sum(ms))
    c = sum(mi * ci for mi, ci in zip(ms, cs)) / m if m > 0 else np.zeros(3)  # pure rotors: no com
    I = sum(Ii + mi * (np.dot(ci - c, ci - c) * np.eye(3) - np.outer(ci - c, ci - c))
            for mi, ci, Ii in zip(ms, cs, Is))
    return m, c, 0.5 * (I + I.T)
