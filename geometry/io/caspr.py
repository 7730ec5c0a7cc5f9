"""Robots from CASPR model files (``*_cables.xml`` plus ``*_bodies.xml``).

CASPR (darwinlau/CASPR) describes a cable robot in two XML documents:

* the cables file: ``<cables default_cable_set="...">`` holding one or more
  ``<cable_set id="...">``, each a list of cables (``<cable_ideal name="..."
  attachment_reference="joint|com">``, or another ``cable_*`` model) whose
  ``<attachments>`` give, per attachment, a ``<link>`` number and a
  ``<location>`` ("x y z", metres). Link 0 is the base, link 1 the platform.
* the bodies file: ``<bodies_system><links><link_rigid num="1" name="...">``
  with the platform joint (``<joint type="SPATIAL_EULER_XYZ">``), its centre of
  mass (``<physical><com_location>``) and its parent (``<parent><num>0</num>
  <location>x y z</location>``).

Frames, as CASPR computes them (``CableAttachmentPoint``, ``SystemModelBodies``):

* a base attachment (link 0) is in the base frame;
* a platform attachment with ``attachment_reference="joint"`` is in the platform
  joint frame; with ``"com"`` it is relative to the centre of mass, so the
  platform anchor is ``com_location + location`` (needs the bodies file);
* the platform joint frame sits at ``parent location + (x, y, z)`` in the base
  frame, rotated by ``R = Rx(α) Ry(β) Rz(γ)`` for ``SPATIAL_EULER_XYZ``
  (scipy's intrinsic ``'XYZ'``). A point b of the platform is therefore at
  ``location_parent + p + R b``; cablespan's pose p is CASPR's q[0:3], so the
  parent location is subtracted from the base anchors. It is zero for CoGiRo.

Without a bodies file the joint is taken to be ``SPATIAL_EULER_XYZ`` with its
parent at the origin, and ``com`` attachments are refused.

CASPR names cables ``"cable 1"``, ``"cable 2"``...: when every name of the set
starts with the word ``cable`` and the remainders are distinct, that word is
dropped, so CASPR's ``"cable 1"`` is cablespan's ``"1"`` (as in the shipped
CoGiRo JSON). Otherwise names are kept as written.

Safety: documents are parsed with expat alone. Any entity declaration (the
vehicle of entity-expansion and external-entity attacks) or reference to an
undeclared entity is refused; the external DTD that CASPR files name in their
``<!DOCTYPE ... SYSTEM ...>`` is never read. defusedxml is not needed.
Every problem raises `InputError` naming the element, XPath style.
"""

from __future__ import annotations

import math
import re
import xml.parsers.expat as expat
from xml.etree.ElementTree import Element, TreeBuilder

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import DEFAULT_CABLE_RADIUS_M, Robot

# CASPR joint type of link 1 → scipy Euler sequence (CASPR's SphericalEulerXYZ:
# R_pe = R_x(alpha) R_y(beta) R_z(gamma)).
JOINT_EULER = {"SPATIAL_EULER_XYZ": "XYZ"}
ATTACHMENT_REFERENCES = ("joint", "com")
_CABLE_PREFIX = re.compile(r"^cable(?:[\s_-]+|(?=\d))(\S.*)$", re.IGNORECASE)


def robot_from_caspr(
    cables_xml: str | bytes,
    bodies_xml: str | bytes | None = None,
    cable_set: str | None = None,
    name: str | None = None,
    *,
    radius_m: float = DEFAULT_CABLE_RADIUS_M,
) -> Robot:
    """A `Robot` from the text of CASPR's cables file (and optionally bodies file).

    cables_xml : the text (not the path) of a ``*_cables.xml`` document
    bodies_xml : the text of the matching ``*_bodies.xml``, or None
    cable_set : id of the ``<cable_set>`` to import; default: the file's
        ``default_cable_set``, or its only set
    name : robot name; default: the platform link's ``name`` in the bodies file,
        else ``"robot"``
    radius_m : cable radius given to every cable (CASPR models have none), metres

    Euler convention ``'XYZ'`` (``SPATIAL_EULER_XYZ``). Metres throughout.
    """
    if isinstance(radius_m, bool) or not isinstance(radius_m, (int, float)):
        raise InputError("radius_m", f"expected a number, got {radius_m!r}")
    if not math.isfinite(radius_m) or radius_m < 0:
        raise InputError("radius_m", f"= {radius_m!r} must be finite and >= 0")
    platform = _platform_link(_parse(bodies_xml, "bodies_xml")) if bodies_xml is not None else None
    root = _parse(cables_xml, "cables_xml")
    if root.tag != "cables":
        raise InputError("cables_xml", f"root element is <{root.tag}>, expected <cables>")
    set_el, set_id = _select_cable_set(root, cable_set)
    set_path = f"/cables/cable_set[@id='{set_id}']"

    raw_names: list[str] = []
    base, plat = [], []
    position: dict[str, int] = {}
    for el in set_el:
        position[el.tag] = position.get(el.tag, 0) + 1
        path = f"{set_path}/{el.tag}[{position[el.tag]}]"
        if not el.tag.startswith("cable_"):
            raise InputError(
                path, f"unknown element <{el.tag}>; expected a cable such as <cable_ideal>"
            )
        cable_name = (el.get("name") or "").strip()
        if not cable_name:
            raise InputError(f"{path}/@name", "is required (a non-empty cable name)")
        if cable_name in raw_names:
            first = raw_names.index(cable_name) + 1
            raise InputError(
                f"{path}/@name", f"duplicate cable name {cable_name!r} (also cable {first})"
            )
        ref = el.get("attachment_reference")
        if ref not in ATTACHMENT_REFERENCES:
            raise InputError(
                f"{path}/@attachment_reference",
                f"= {ref!r}; expected one of {list(ATTACHMENT_REFERENCES)}",
            )
        anchors = _attachments(el, path)
        a_base, b_plat = anchors[0], anchors[1]
        if ref == "com":
            if platform is None or platform["com"] is None:
                raise InputError(
                    f"{path}/@attachment_reference",
                    "= 'com' needs the bodies file with the platform's <com_location>",
                )
            b_plat = b_plat + platform["com"]
        if platform is not None:
            a_base = a_base - platform["parent_location"]
        raw_names.append(cable_name)
        base.append(a_base)
        plat.append(b_plat)
    if not raw_names:
        raise InputError(set_path, "contains no cable")

    euler = platform["euler"] if platform is not None else "XYZ"
    robot_name = name if name is not None else (platform["name"] if platform else None) or "robot"
    extra: dict = {"source": "CASPR", "cable_set": set_id}
    if platform is not None:
        if platform["com"] is not None:
            extra["com"] = platform["com"].tolist()
        if platform["q_initial"] is not None:
            extra["initial_pose"] = platform["q_initial"].tolist()
        if platform["q_range"] is not None:
            extra["workspace"] = caspr_workspace_dict(*platform["q_range"], platform)
    return Robot(
        name=str(robot_name),
        euler=EulerConvention(euler),
        names=_cable_names(raw_names),
        base_anchors=np.array(base, dtype=np.float64),
        platform_anchors=np.array(plat, dtype=np.float64),
        radii=np.full(len(raw_names), float(radius_m)),
        description=f"Imported from CASPR model files, cable set {set_id!r}",
        extra=extra,
    )


def _parse(text: str | bytes, field: str) -> Element:
    """Parse an XML document with expat, refusing entity declarations and references."""
    if not isinstance(text, (str, bytes)):
        raise InputError(field, f"expected the XML text, got {type(text).__name__}")
    builder = TreeBuilder()
    parser = expat.ParserCreate()

    def refuse_entity(entity_name, *_args):
        raise InputError(
            field, f"declares or uses the entity {entity_name!r}; XML entities are not accepted"
        )

    def refuse_external(*_args):
        raise InputError(field, "refers to an external entity; XML entities are not accepted")

    parser.EntityDeclHandler = refuse_entity
    parser.UnparsedEntityDeclHandler = refuse_entity
    parser.SkippedEntityHandler = refuse_entity
    parser.ExternalEntityRefHandler = refuse_external
    parser.StartElementHandler = builder.start
    parser.EndElementHandler = builder.end
    parser.CharacterDataHandler = builder.data
    try:
        parser.Parse(text, True)
    except expat.ExpatError as exc:
        raise InputError(field, f"unparseable XML: {exc}") from None
    return builder.close()


def _select_cable_set(root: Element, wanted: str | None) -> tuple[Element, str]:
    sets = root.findall("cable_set")
    if not sets:
        raise InputError("/cables/cable_set", "is required: the file has no <cable_set>")
    ids = [s.get("id") for s in sets]
    if wanted is None:
        wanted = root.get("default_cable_set")
        if wanted is None:
            if len(sets) > 1:
                raise InputError(
                    "cable_set", f"the file has several cable sets {ids} and no default_cable_set"
                )
            wanted = ids[0]
    if wanted not in ids:
        raise InputError("cable_set", f"no <cable_set id={wanted!r}> in the cables file; has {ids}")
    return sets[ids.index(wanted)], str(wanted)


def _attachments(cable: Element, path: str) -> tuple[np.ndarray, np.ndarray]:
    """(base anchor, platform anchor) of a cable, as written in its <attachments>."""
    holder = cable.find("attachments")
    if holder is None:
        raise InputError(f"{path}/attachments", "is required")
    by_link: dict[int, np.ndarray] = {}
    count = 0
    for el in holder:
        count += 1
        apath = f"{path}/attachments/{el.tag}[{count}]"
        if el.tag != "attachment":
            raise InputError(
                apath, f"<{el.tag}> is not supported; expected <attachment> (a fixed point)"
            )
        link_text = _text(el, "link", apath)
        if link_text not in ("0", "1"):
            raise InputError(
                f"{apath}/link",
                f"= {link_text!r}; expected 0 (base) or 1 (platform): cablespan models a "
                "single platform",
            )
        link = int(link_text)
        if link in by_link:
            raise InputError(
                f"{apath}/link", f"= {link}: the cable already has an attachment there"
            )
        by_link[link] = _vector3(_text(el, "location", apath), f"{apath}/location")
    if count > 2:
        raise InputError(
            f"{path}/attachments",
            f"has {count} attachments; cablespan models a cable as one straight segment "
            "from the base (link 0) to the platform (link 1)",
        )
    for link, role in ((0, "base"), (1, "platform")):
        if link not in by_link:
            raise InputError(
                f"{path}/attachments/attachment",
                f"is missing: no attachment on link {link} (the {role})",
            )
    return by_link[0], by_link[1]


def _platform_link(root: Element) -> dict:
    """The platform (link 1) of a bodies file: name, Euler sequence, frames."""
    if root.tag != "bodies_system":
        raise InputError("bodies_xml", f"root element is <{root.tag}>, expected <bodies_system>")
    links = root.find("links")
    if links is None:
        raise InputError("/bodies_system/links", "is required")
    bodies = list(links)
    if not bodies:
        raise InputError("/bodies_system/links/link_rigid", "is required: the file has no link")
    if len(bodies) > 1 or bodies[0].tag != "link_rigid":
        tags = [b.tag for b in bodies]
        raise InputError(
            "/bodies_system/links",
            f"holds {tags}; cablespan imports a single rigid platform (one <link_rigid>)",
        )
    link = bodies[0]
    path = "/bodies_system/links/link_rigid"
    if link.get("num") != "1":
        raise InputError(f"{path}/@num", f"= {link.get('num')!r}; expected '1'")
    joint = link.find("joint")
    if joint is None:
        raise InputError(f"{path}/joint", "is required")
    jtype = joint.get("type")
    if jtype not in JOINT_EULER:
        raise InputError(
            f"{path}/joint/@type", f"= {jtype!r}; supported joint types: {sorted(JOINT_EULER)}"
        )
    parent = link.find("parent")
    if parent is None:
        raise InputError(f"{path}/parent", "is required")
    parent_num = _text(parent, "num", f"{path}/parent")
    if parent_num != "0":
        raise InputError(f"{path}/parent/num", f"= {parent_num!r}; expected 0 (the base)")
    parent_location = _vector3(
        _text(parent, "location", f"{path}/parent"), f"{path}/parent/location"
    )
    com = None
    com_el = link.find("physical/com_location")
    if com_el is not None:
        com = _vector3(com_el.text or "", f"{path}/physical/com_location")
    q_initial = None
    if joint.get("q_initial") is not None:
        q_initial = _numbers(joint.get("q_initial"), f"{path}/joint/@q_initial", 6)
    q_range = None
    if joint.get("q_min") is not None or joint.get("q_max") is not None:
        if joint.get("q_min") is None or joint.get("q_max") is None:
            missing = "q_min" if joint.get("q_min") is None else "q_max"
            raise InputError(f"{path}/joint/@{missing}", "is required with the other bound")
        q_min = _numbers(joint.get("q_min"), f"{path}/joint/@q_min", 6)
        q_max = _numbers(joint.get("q_max"), f"{path}/joint/@q_max", 6)
        for k in range(6):
            if q_min[k] > q_max[k]:
                raise InputError(
                    f"{path}/joint/@q_min",
                    f"[{k}] = {q_min[k]:g} is above q_max[{k}] = {q_max[k]:g}",
                )
        q_range = (q_min, q_max)
    return {
        "name": link.get("name"),
        "euler": JOINT_EULER[jtype],
        "joint_type": jtype,
        "parent_location": parent_location,
        "com": com,
        "q_initial": q_initial,
        "q_range": q_range,
    }


def caspr_workspace_dict(q_min: np.ndarray, q_max: np.ndarray, platform: dict) -> dict:
    """The workspace document of the bodies' ``q_min``/``q_max``, in the robot's frames.

    CASPR's joint coordinates are x, y, z in metres relative to the parent location,
    then the three angles of the joint type in radians. cablespan's pose p is
    CASPR's q[0:3] (the parent location is taken out of the base anchors, see the
    module docstring). The robot's Euler sequence is the joint type's
    (`JOINT_EULER`: ``SPATIAL_EULER_XYZ`` is R = Rx(q3) Ry(q4) Rz(q5), scipy's
    intrinsic ``'XYZ'``), so angle j of the workspace box is CASPR's q[3 + j], and the
    box of q is the same set of rotations; the conversion is radians to degrees
    (tests/test_caspr.py checks it against scipy's Rotation). The ``source`` key says
    where the box comes from (`cablespan.service.documents` makes it a note)."""
    sequence = platform["euler"]
    return {
        "position": {"min": q_min[:3].tolist(), "max": q_max[:3].tolist()},
        "orientation": {
            "min": np.rad2deg(q_min[3:]).tolist(),
            "max": np.rad2deg(q_max[3:]).tolist(),
        },
        "source": (
            f"CASPR bodies q_min/q_max (joint {platform['joint_type']}: the robot's "
            f"{sequence!r} Euler angles)"
        ),
    }


def _text(parent: Element, tag: str, path: str) -> str:
    el = parent.find(tag)
    if el is None:
        raise InputError(f"{path}/{tag}", "is required")
    return (el.text or "").strip()


def _numbers(text: str, field: str, count: int) -> np.ndarray:
    parts = text.split()
    if len(parts) != count:
        raise InputError(field, f"= {text.strip()!r}; expected {count} numbers")
    try:
        values = np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError:
        raise InputError(field, f"= {text.strip()!r}; expected {count} numbers") from None
    if not np.all(np.isfinite(values)):
        raise InputError(field, f"= {text.strip()!r} is not finite")
    return values


def _vector3(text: str, field: str) -> np.ndarray:
    return _numbers(text, field, 3)


def _cable_names(raw: list[str]) -> tuple[str, ...]:
    """Drop a leading word 'cable' common to every name when the rest stay distinct."""
    stripped = [_CABLE_PREFIX.match(n) for n in raw]
    if all(stripped):
        short = [m.group(1).strip() for m in stripped]
        if len(set(short)) == len(short):
            return tuple(short)
    return tuple(raw)
