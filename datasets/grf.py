"""Ground reaction ``.mot`` files with OpenSim ExternalLoads column groups, and the ``.xml``."""

from __future__ import annotations

import dataclasses
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from xml.parsers import expat
from types import MappingProxyType

import numpy as np

from ._records import ExternalLoad, ForceGroup, GroundReactions
from ._text import readonly
from .errors import DataFormatError
from .opensim import parse_storage

_GROUP = re.compile(r"^(?:(?P<prefix>.+?)_)?ground_(?P<kind>force_v|force_p|torque_)(?P<axis>[xyz])$")


def _identifier(prefix: str, kind: str) -> str:
    return f"{prefix}_ground_{kind}" if prefix else f"ground_{kind}"


def read_grf(path, external_loads=None) -> GroundReactions:
    """Read a ground reaction ``.mot`` and split it into force groups.

    Groups are found from column names ``[<prefix>_]ground_force_v{x,y,z}`` (force, N),
    ``..._ground_force_p{x,y,z}`` (centre of pressure, m) and ``..._ground_torque_{x,y,z}``
    (N m); the group key is the prefix ("" for none, "1", "l", "r", ...). Force and point are
    required; a group without torque columns gets zero torque. ``external_loads`` (an ``.xml``
    path or the mapping of :func:`read_external_loads`) sets each group's ``body``.
    Values are in the ground frame, as in the file (OpenSim: x forward, y up, z right).
    """
    parsed = parse_storage(path)
    st = parsed.storage
    found: dict[str, dict[tuple[str, str], int]] = {}
    for k, c in enumerate(st.columns):
        m = _GROUP.match(c)
        if m:
            found.setdefault(m["prefix"] or "", {})[(m["kind"], m["axis"])] = k
    if not found:
        raise DataFormatError(st.source, parsed.label_line, "ground_force_vx", "no ground reaction columns")
    groups: dict[str, ForceGroup] = {}
    for prefix, cols in found.items():
        arrays = {}
        for kind in ("force_v", "force_p", "torque_"):
            present = [a for a in "xyz" if (kind, a) in cols]
            if not present and kind == "torque_":
                arrays[kind] = np.zeros((st.n, 3))
                continue
            for a in "xyz":
                if (kind, a) not in cols:
                    raise DataFormatError(st.source, parsed.label_line, _identifier(prefix, kind) + a, "missing column")
            arrays[kind] = st.data[:, [cols[(kind, a)] for a in "xyz"]]
        groups[prefix] = ForceGroup(
            key=prefix,
            force=readonly(arrays["force_v"]),
            point=readonly(arrays["force_p"]),
            torque=readonly(arrays["torque_"]),
            force_identifier=_identifier(prefix, "force_v"),
            point_identifier=_identifier(prefix, "force_p"),
            torque_identifier=_identifier(prefix, "torque_"),
        )
    if external_loads is not None:
        loads = external_loads if isinstance(external_loads, Mapping) else read_external_loads(external_loads)
        groups = _assign_bodies(st.source, parsed.label_line, groups, loads)
    return GroundReactions(
        time=st.time,
        columns=st.columns,
        data=st.data,
        units=st.units,
        source=st.source,
        header=st.header,
        groups=MappingProxyType(groups),
        title=st.title,
    )


def _assign_bodies(source, line, groups, loads) -> dict[str, ForceGroup]:
    out = dict(groups)
    by_id = {g.force_identifier: g for g in groups.values()}
    for body, load in loads.items():
        g = by_id.get(load.force_identifier)
        if g is None:
            raise DataFormatError(source, line, load.force_identifier + "x", f"ExternalForce {load.name!r} ({body}) names columns the file lacks")
        if load.point_identifier != g.point_identifier:
            raise DataFormatError(source, line, load.point_identifier + "x", f"ExternalForce {load.name!r}: point columns do not match {g.point_identifier}")
        out[g.key] = dataclasses.replace(g, body=body)
    return out


def _parse_xml(source: str):
    """(root, {id(element): start line}) from one expat pass and one ElementTree pass."""
    with open(source, "rb") as fh:
        data = fh.read()
    starts: list[int] = []
    p = expat.ParserCreate()
    p.StartElementHandler = lambda name, attrs: starts.append(p.CurrentLineNumber)
    try:
        p.Parse(data, True)
        root = ET.fromstring(data)
    except expat.ExpatError as e:
        raise DataFormatError(source, e.lineno, None, f"not well-formed XML: {e}") from None
    except (ET.ParseError, ValueError, LookupError) as e:  # LookupError: unknown declared encoding
        raise DataFormatError(source, None, None, f"not well-formed XML: {e}") from None
    return root, {id(el): ln for el, ln in zip(root.iter(), starts)}


def read_external_loads(xml_path) -> dict[str, ExternalLoad]:
    """Read an OpenSim ExternalLoads ``.xml``: ``{applied_to_body: ExternalLoad}``.

    Each :class:`ExternalLoad` carries the column identifiers (``force_identifier`` such as
    ``"1_ground_force_v"``, ``point_identifier``, ``torque_identifier``) and frames.
    """
    source = os.fspath(xml_path)
    root, lines = _parse_xml(source)
    ext = root if root.tag == "ExternalLoads" else root.find(".//ExternalLoads")
    if ext is None:
        raise DataFormatError(source, lines.get(id(root)), "ExternalLoads", "no <ExternalLoads> element")
    datafile = (ext.findtext("datafile") or "").strip() or None
    out: dict[str, ExternalLoad] = {}
    for ef in ext.iter("ExternalForce"):
        line = lines.get(id(ef))

        def text(tag, default=None, ef=ef, line=line):
            v = ef.findtext(tag)
            if v is None or not v.strip():
                if default is None:
                    raise DataFormatError(source, line, tag, f"ExternalForce {ef.get('name', '')!r} has no <{tag}>")
                return default
            return v.strip()

        body = text("applied_to_body")
        if body in out:
            raise DataFormatError(source, line, "applied_to_body", f"two ExternalForces act on {body!r}")
        out[body] = ExternalLoad(
            name=ef.get("name", ""),
            applied_to_body=body,
            force_identifier=text("force_identifier"),
            point_identifier=text("point_identifier"),
            torque_identifier=text("torque_identifier", ""),
            force_expressed_in_body=text("force_expressed_in_body", "ground"),
            point_expressed_in_body=text("point_expressed_in_body", "ground"),
            disabled=text("isDisabled", "false").lower() == "true",
            datafile=datafile,
        )
    if not out:
        raise DataFormatError(source, lines.get(id(ext)), "ExternalForce", "no <ExternalForce> elements")
    return out
