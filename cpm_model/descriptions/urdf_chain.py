"""Forward kinematics of a URDF kinematic tree as CasADi expressions.

:class:`UrdfChain` reads the ``<joint>`` elements of a URDF (``revolute``,
``continuous``, ``prismatic`` and ``fixed`` joints) and builds, for any link,
its placement in the root-link frame as a CasADi expression or function of the
joint vector ``q``.  Everything is in URDF units: metres and radians.

Conventions (as the URDF specification defines them):

* ``<origin xyz rpy>`` is the joint frame in the parent-link frame, with
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``;
* a revolute or continuous joint rotates the child frame by ``q`` about the
  unit ``<axis>`` expressed in the joint frame; a prismatic joint translates it
  by ``q * axis``; the child-link frame is the joint frame after that motion.

``q`` holds one value per movable joint, in the order of
:attr:`UrdfChain.joint_names`: depth-first (pre-order) from the root link,
visiting the child joints of a link in their document order.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
from lxml import etree

from cpm_model.core.exceptions import InputError, ModelFileError
from cpm_model.core.guarded_files import read_input_bytes

__all__ = ["UrdfChain"]

_MOVABLE = frozenset({"continuous", "prismatic", "revolute"})
_SUPPORTED = _MOVABLE | {"fixed"}


@dataclass(frozen=True)
class _Joint:
    """One URDF joint; ``index`` is its slot in ``q`` (-1 for fixed joints)."""

    name: str
    kind: str
    parent: str
    child: str
    origin: tuple[tuple[float, ...], ...]  # 4x4 joint frame in the parent-link frame
    axis: tuple[float, float, float]  # unit vector in the joint frame
    index: int


@dataclass(frozen=True)
class UrdfChain:
    """Symbolic forward kinematics of a URDF tree (metres, radians).

    Build it with :meth:`from_file` or :meth:`from_string`.  ``q`` is a vector
    of length :attr:`nq` ordered as :attr:`joint_names` (radians for revolute
    and continuous joints, metres for prismatic ones).
    """

    source: str
    root_link: str
    joint_names: tuple[str, ...]
    link_names: tuple[str, ...]
    _joints: tuple[_Joint, ...] = field(repr=False)
    _parent_joint: Mapping[str, _Joint] = field(repr=False, compare=False)
    _cache: dict[tuple[str, str], ca.Function] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    # ------------------------------------------------------------ construction
    @classmethod
    def from_file(cls, path: str | Path) -> UrdfChain:
        """Read a URDF file."""
        data = read_input_bytes(path, "a URDF file", error=ModelFileError)
        return cls._from_bytes(data, str(path))

    @classmethod
    def from_string(cls, xml: str | bytes, source: str = "<string>") -> UrdfChain:
        """Read a URDF document given as text; ``source`` names it in error messages."""
        data = xml.encode("utf-8") if isinstance(xml, str) else bytes(xml)
        return cls._from_bytes(data, source)

    @classmethod
    def _from_bytes(cls, data: bytes, source: str) -> UrdfChain:
        root = _parse_xml(data, source)
        links = [el.get("name") for el in root.findall("link")]
        if any(not name for name in links):
            raise ModelFileError(f"{source}: a <link> has no name attribute")
        duplicates = sorted({name for name in links if links.count(name) > 1})
        if duplicates:
            raise ModelFileError(f"{source}: link '{duplicates[0]}' is declared more than once")
        raw = [_parse_joint(el, source, set(links)) for el in root.findall("joint")]

        parent_of: dict[str, dict[str, Any]] = {}
        children: dict[str, list[dict[str, Any]]] = {name: [] for name in links}
        names: set[str] = set()
        for joint in raw:
            if joint["name"] in names:
                raise ModelFileError(
                    f"{source}: joint '{joint['name']}' is declared more than once"
                )
            names.add(joint["name"])
            if joint["child"] in parent_of:
                raise ModelFileError(
                    f"{source}: link '{joint['child']}' is the child of joints "
                    f"'{parent_of[joint['child']]['name']}' and '{joint['name']}'; "
                    "expected a tree"
                )
            parent_of[joint["child"]] = joint
            children[joint["parent"]].append(joint)

        roots = [name for name in links if name not in parent_of]
        if len(roots) != 1:
            found = ", ".join(f"'{r}'" for r in roots) or "none (the joints form a loop)"
            raise ModelFileError(
                f"{source}: expected exactly one root link (a link that is no joint's "
                f"child), found {found}"
            )

        ordered: list[dict[str, Any]] = []  # pre-order depth-first, children in document order
        order = [roots[0]]
        stack = list(reversed(children[roots[0]]))
        while stack:
            joint = stack.pop()
            ordered.append(joint)
            order.append(joint["child"])
            stack.extend(reversed(children[joint["child"]]))
        if len(order) != len(links):  # unreachable only if a loop hangs off no root
            lost = next(name for name in links if name not in set(order))
            raise ModelFileError(f"{source}: link '{lost}' is not reachable from the root link")
        movable = [j["name"] for j in ordered if j["kind"] in _MOVABLE]
        dfs = tuple(
            _Joint(index=movable.index(j["name"]) if j["kind"] in _MOVABLE else -1, **j)
            for j in ordered
        )
        return cls(
            source=source,
            root_link=roots[0],
            joint_names=tuple(movable),
            link_names=tuple(order),
            _joints=dfs,
            _parent_joint=MappingProxyType({j.child: j for j in dfs}),
        )

    @property
    def nq(self) -> int:
        """Number of movable joints (length of ``q``)."""
        return len(self.joint_names)

    # ------------------------------------------------------------ kinematics
    def placement_expr(self, q: Any, link: str) -> Any:
        """4×4 homogeneous transform of ``link``'s frame in the root frame (metres).

        ``q`` may be a CasADi SX/MX vector of length :attr:`nq` (returns an
        expression of the same type) or numeric (numpy array, list, DM: returns
        a numpy array).
        """
        path = self._path(link)
        if isinstance(q, (ca.SX, ca.MX)):
            if not q.is_vector() or q.numel() != self.nq:
                raise InputError(f"{self.source}: q has shape {q.shape}, expected ({self.nq}, 1)")
            kind = type(q)
            transform: Any = kind.eye(4)  # of q's kind (SX or MX)
            for joint in path:
                transform = ca.mtimes(transform, kind(ca.DM(joint.origin)))
                if joint.index >= 0:
                    transform = ca.mtimes(transform, _motion(joint, q[joint.index], kind))
            return transform
        qn = self._numeric_q(q)
        placement = np.eye(4)
        for joint in path:
            placement = placement @ np.array(joint.origin)
            if joint.index >= 0:
                placement = placement @ _motion(joint, float(qn[joint.index]), None)
        return placement

    def placement_fun(self, link: str, name: str | None = None) -> ca.Function:
        """CasADi function ``q (nq×1) → T (4×4)``: ``link``'s placement in the root frame."""
        if name is None and ("placement", link) in self._cache:
            return self._cache[("placement", link)]
        q = ca.SX.sym("q", self.nq)
        fun = ca.Function(
            name or _fun_name("placement", link), [q], [self.placement_expr(q, link)], ["q"], ["T"]
        )
        if name is None:
            self._cache[("placement", link)] = fun
        return fun

    def position_fun(self, link: str, name: str | None = None) -> ca.Function:
        """CasADi function ``q → p (3×1)``: ``link``'s origin in the root frame (metres)."""
        if name is None and ("position", link) in self._cache:
            return self._cache[("position", link)]
        q = ca.SX.sym("q", self.nq)
        p = self.placement_expr(q, link)[:3, 3]
        fun = ca.Function(name or _fun_name("position", link), [q], [p], ["q"], ["p"])
        if name is None:
            self._cache[("position", link)] = fun
        return fun

    def jacobian_fun(self, link: str, name: str | None = None) -> ca.Function:
        """CasADi function ``q → J (6×nq)``: spatial Jacobian of ``link`` in root axes.

        Rows 0–2 are the linear velocity of the link origin (metres per unit of
        ``q``), rows 3–5 the angular velocity, both in the root frame's axes.
        The linear part is ``casadi.jacobian`` of the position; the angular
        part is ``vee(dR/dq_i · Rᵀ)`` per column.
        """
        if name is None and ("jacobian", link) in self._cache:
            return self._cache[("jacobian", link)]
        q = ca.SX.sym("q", self.nq)
        transform = self.placement_expr(q, link)
        rot = transform[:3, :3]
        jac_rot = ca.jacobian(ca.vec(rot), q)  # 9×nq, column-major vec(R)
        angular = ca.SX(3, self.nq)
        for i in range(self.nq):
            w = ca.mtimes(ca.reshape(jac_rot[:, i], 3, 3), rot.T)
            angular[:, i] = 0.5 * ca.vertcat(
                w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1]
            )
        jac = ca.vertcat(ca.jacobian(transform[:3, 3], q), angular)
        fun = ca.Function(name or _fun_name("jacobian", link), [q], [jac], ["q"], ["J"])
        if name is None:
            self._cache[("jacobian", link)] = fun
        return fun

    def placement(self, q: Any, link: str) -> np.ndarray:
        """Numeric :meth:`placement_expr`: 4×4 numpy array (metres)."""
        return self.placement_expr(self._numeric_q(q), link)

    def position(self, q: Any, link: str) -> np.ndarray:
        """Numeric link-origin position in the root frame, shape (3,) (metres)."""
        return self.placement(q, link)[:3, 3].copy()

    def jacobian(self, q: Any, link: str) -> np.ndarray:
        """Numeric :meth:`jacobian_fun`: 6×nq numpy array."""
        return np.array(self.jacobian_fun(link)(self._numeric_q(q)).full(), dtype=float)

    # ------------------------------------------------------------ Pinocchio interop
    def pinocchio_order(self, model: Any) -> tuple[int, ...]:
        """For each joint of :attr:`joint_names`, its index in Pinocchio's velocity vector.

        This is the Jacobian column (``model.idx_vs``) and, for revolute and
        prismatic joints, also the index in Pinocchio's ``q``; use
        :meth:`pinocchio_q` to build a full Pinocchio configuration (continuous
        joints take two entries, cos and sin, there).
        """
        return tuple(self._pinocchio_joint(model, name)[1] for name in self.joint_names)

    def pinocchio_q(self, q: Any, model: Any) -> np.ndarray:
        """Pinocchio configuration vector of ``model`` equal to our ``q``."""
        qn = self._numeric_q(q)
        out = np.zeros(model.nq)
        for value, name in zip(qn, self.joint_names, strict=True):
            idx_q, _, nq = self._pinocchio_joint(model, name)
            if nq == 2:
                out[idx_q : idx_q + 2] = math.cos(value), math.sin(value)
            else:
                out[idx_q] = value
        return out

    # ------------------------------------------------------------ helpers
    def _pinocchio_joint(self, model: Any, name: str) -> tuple[int, int, int]:
        if model.nv != self.nq:
            raise InputError(
                f"{self.source}: Pinocchio model has nv={model.nv}, expected {self.nq}"
            )
        if not model.existJointName(name):
            raise InputError(f"{self.source}: Pinocchio model has no joint '{name}'")
        jid = model.getJointId(name)
        return int(model.idx_qs[jid]), int(model.idx_vs[jid]), int(model.nqs[jid])

    def _path(self, link: str) -> list[_Joint]:
        if link not in self._parent_joint and link != self.root_link:
            raise InputError(f"{self.source}: no link '{link}' in the model")
        path = []
        while link != self.root_link:
            joint = self._parent_joint[link]
            path.append(joint)
            link = joint.parent
        return path[::-1]

    def _numeric_q(self, q: Any) -> np.ndarray:
        if isinstance(q, (ca.SX, ca.MX)):
            raise InputError(
                f"{self.source}: expected a numeric q, got a symbolic {type(q).__name__}"
            )
        arr = np.asarray(q, dtype=float)
        if arr.size != self.nq or (arr.ndim == 2 and 1 not in arr.shape) or arr.ndim > 2:
            raise InputError(f"{self.source}: q has shape {arr.shape}, expected ({self.nq},)")
        arr = arr.reshape(-1)
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{self.source}: q contains non-finite values")
        return arr


def _parse_xml(data: bytes, source: str) -> Any:
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False)
    try:
        tree = etree.ElementTree(etree.fromstring(data, parser))
    except etree.XMLSyntaxError as exc:
        raise ModelFileError(f"{source}: not well-formed XML ({exc})") from exc
    info = tree.docinfo
    dtd = info.internalDTD
    if dtd is not None and list(dtd.entities()):
        raise ModelFileError(
            f"{source}: the DOCTYPE declares entities, which are not accepted in a URDF"
        )
    if info.system_url or info.public_id:
        dtd_ref = info.system_url or info.public_id
        raise ModelFileError(
            f"{source}: the DOCTYPE references an external DTD ({dtd_ref}), which is not "
            "accepted in a URDF; expected plain XML"
        )
    root = tree.getroot()
    if root.tag != "robot":
        raise ModelFileError(f"{source}: root element is <{root.tag}>, expected <robot>")
    return root


def _parse_joint(el: Any, source: str, links: set[str]) -> dict[str, Any]:
    name = el.get("name")
    if not name:
        raise ModelFileError(f"{source}: line {el.sourceline}: a <joint> has no name attribute")
    where = f"{source}: joint '{name}'"
    kind = el.get("type")
    if kind not in _SUPPORTED:
        raise ModelFileError(
            f"{where} has type '{kind}', expected one of {', '.join(sorted(_SUPPORTED))}"
        )
    if el.find("mimic") is not None:
        raise ModelFileError(f"{where} has a <mimic> element; mimic joints are not supported")
    ends = {}
    for tag in ("parent", "child"):
        sub = el.find(tag)
        ends[tag] = sub.get("link") if sub is not None else None
        if not ends[tag]:
            raise ModelFileError(f"{where} has no <{tag} link=...>")
        if ends[tag] not in links:
            raise ModelFileError(f"{where}: {tag} link '{ends[tag]}' does not exist")
    origin = el.find("origin")
    xyz = _floats(origin, "xyz", (0.0, 0.0, 0.0), where)
    rpy = _floats(origin, "rpy", (0.0, 0.0, 0.0), where)
    axis = np.array(_floats(el.find("axis"), "xyz", (1.0, 0.0, 0.0), where))
    norm = float(np.linalg.norm(axis))
    if kind in _MOVABLE and norm < 1e-12:
        raise ModelFileError(f"{where} has a zero <axis>, expected a nonzero direction")
    axis = axis / norm if norm >= 1e-12 else np.array([1.0, 0.0, 0.0])
    frame = np.eye(4)
    frame[:3, :3] = pin.rpy.rpyToMatrix(*rpy)
    frame[:3, 3] = xyz
    return {
        "name": name,
        "kind": kind,
        "parent": ends["parent"],
        "child": ends["child"],
        "origin": tuple(tuple(float(v) for v in row) for row in frame),
        "axis": tuple(float(v) for v in axis),
    }


def _floats(el: Any, attr: str, default: tuple[float, ...], where: str) -> tuple[float, ...]:
    text = el.get(attr) if el is not None else None
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ModelFileError(f'{where}: <{el.tag} {attr}="{text}">, expected three finite numbers')
    return values


def _motion(joint: _Joint, qi: Any, kind: type[ca.SX] | type[ca.MX] | None) -> Any:
    """Joint motion transform (4×4) for value ``qi``; numpy when ``kind`` is None."""
    axis = np.array(joint.axis)
    if kind is None:
        out = np.eye(4)
        if joint.kind == "prismatic":
            out[:3, 3] = qi * axis
        else:
            out[:3, :3] = pin.exp3(qi * axis)
        return out
    expr = kind.eye(4)
    if joint.kind == "prismatic":
        expr[:3, 3] = qi * ca.DM(axis)
    else:
        k = ca.skew(ca.DM(axis))  # Rodrigues: R = I + sin(q) K + (1 - cos(q)) K²
        expr[:3, :3] = ca.DM.eye(3) + ca.sin(qi) * k + (1 - ca.cos(qi)) * ca.mtimes(k, k)
    return expr


def _fun_name(prefix: str, link: str) -> str:
    return f"{prefix}_{re.sub(r'[^0-9A-Za-z_]', '_', link)}"
