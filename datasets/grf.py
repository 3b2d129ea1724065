"""Ground reaction ``.mot`` files with OpenSim ExternalLoads column groups, and the ``.xml``."""

from __future__ import annotations

import dataclasses
import os
import pathlib
import re
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from ._records import ExternalLoad, ExternalLoadsFile, ForceGroup, GroundReactions
from ._text import readonly
from ._xml import parse_xml
from .errors import DataFormatError
from .opensim import parse_storage

# [<prefix>_]ground_force_[<infix>_]v{x,y,z}, ..._p{x,y,z}, [<prefix>_]ground_torque_[<infix>_]{x,y,z}
_GROUP = re.compile(
    r"^(?:(?P<prefix>.+?)_)?ground_(?:(?P<force>force)_(?:(?P<finfix>[A-Za-z0-9]+)_)?(?P<sub>[vp])"
    r"|(?P<torque>torque)_(?:(?P<tinfix>[A-Za-z0-9]+)_)?)(?P<axis>[xyz])$"
)


def _group_column(label: str):
    """(group key, kind "force_v"/"force_p"/"torque_", axis) of a ground reaction column, or None."""
    m = _GROUP.match(label)
    if m is None:
        return None
    infix = m["finfix"] if m["force"] else m["tinfix"]
    kind = f"force_{m['sub']}" if m["force"] else "torque_"
    return "_".join(x for x in (m["prefix"], infix) if x), kind, m["axis"]


def read_grf(path: str | os.PathLike[str], external_loads: str | os.PathLike[str] | None = None) -> GroundReactions:
    """Read a ground reaction ``.mot`` and split it into force groups.

    Groups are found from column names ``[<prefix>_]ground_force_v{x,y,z}`` (force, N),
    ``..._ground_force_p{x,y,z}`` (centre of pressure, m) and ``..._ground_torque_{x,y,z}``
    (N m), also with a side between the words (``ground_force_r_vx``, ``ground_torque_r_x``);
    the group key is the prefix and side ("" for none, "1", "l", "r", ...). Force and point are
    required; a group without torque columns gets zero torque. ``external_loads`` (an ``.xml``
    path or the mapping of :func:`read_external_loads`) sets each group's ``body``.
    Values are in the ground frame, as in the file (OpenSim: x forward, y up, z right).
    """
    parsed = parse_storage(path)
    st = parsed.storage
    found: dict[str, dict[tuple[str, str], int]] = {}
    for k, c in enumerate(st.columns):
        parts = _group_column(c)
        if parts:
            found.setdefault(parts[0], {})[parts[1:]] = k
    if not found:
        raise DataFormatError(st.source, parsed.label_line, "ground_force_vx", "no ground reaction columns")
    groups: dict[str, ForceGroup] = {}
    for prefix, cols in found.items():
        arrays, identifiers = {}, {}
        for kind in ("force_v", "force_p", "torque_"):
            present = [a for a in "xyz" if (kind, a) in cols]
            example = st.columns[cols[(kind, present[0])]] if present else None
            identifiers[kind] = example[:-1] if example else _identifier_like(st.columns[next(iter(cols.values()))], kind)
            if not present and kind == "torque_":
                arrays[kind] = np.zeros((st.n, 3))
                continue
            for a in "xyz":
                if (kind, a) not in cols:
                    raise DataFormatError(st.source, parsed.label_line, identifiers[kind] + a, "missing column")
            arrays[kind] = st.data[:, [cols[(kind, a)] for a in "xyz"]]
        groups[prefix] = ForceGroup(
            key=prefix,
            force=readonly(arrays["force_v"]),
            point=readonly(arrays["force_p"]),
            torque=readonly(arrays["torque_"]),
            force_identifier=identifiers["force_v"],
            point_identifier=identifiers["force_p"],
            torque_identifier=identifiers["torque_"],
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


def _identifier_like(label: str, kind: str) -> str:
    """The identifier of `kind` in the naming of another column of the same group."""
    m = _GROUP.match(label)
    assert m is not None, f"{label!r} is a column of a ground-reaction group"
    prefix = f"{m['prefix']}_" if m["prefix"] else ""
    infix = (m["finfix"] if m["force"] else m["tinfix"]) or ""
    side = f"{infix}_" if infix else ""
    return f"{prefix}ground_torque_{side}" if kind == "torque_" else f"{prefix}ground_force_{side}{kind[-1]}"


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


def read_external_loads_file(xml_path: str | os.PathLike[str]) -> ExternalLoadsFile:
    """Read an OpenSim ExternalLoads ``.xml`` with every ``<ExternalForce>`` in file order.

    Each `ExternalLoad` carries its column identifiers (``force_identifier`` such as
    ``"1_ground_force_v"``, ``point_identifier`` and ``torque_identifier``, either of which may
    be empty), frames and the line of its element; ``datafile`` is resolved against the xml's
    folder, as OpenSim resolves it. **Raises:** `DataFormatError` (file, line, element).
    """
    source, root, lines = parse_xml(xml_path)
    ext = root if root.tag == "ExternalLoads" else root.find(".//ExternalLoads")
    if ext is None:
        raise DataFormatError(source, lines.get(id(root)), "ExternalLoads", "no <ExternalLoads> element")
    datafile = (ext.findtext("datafile") or "").strip() or None
    forces = []
    for ef in ext.iter("ExternalForce"):
        line = lines.get(id(ef))

        def text(tag, default=None, ef=ef, line=line):
            v = ef.findtext(tag)
            if v is None or not v.strip():
                if default is None:
                    raise DataFormatError(source, line, tag, f"ExternalForce {ef.get('name', '')!r} has no <{tag}>")
                return default
            return v.strip()

        force_id, torque_id = text("force_identifier", ""), text("torque_identifier", "")
        if not force_id and not torque_id:
            raise DataFormatError(source, line, "force_identifier", f"ExternalForce {ef.get('name', '')!r} names neither a force nor a torque")
        forces.append(ExternalLoad(
            name=ef.get("name", ""), applied_to_body=text("applied_to_body"), force_identifier=force_id,
            point_identifier=text("point_identifier", ""), torque_identifier=torque_id,
            force_expressed_in_body=text("force_expressed_in_body", "ground"),
            point_expressed_in_body=text("point_expressed_in_body", "ground"),
            disabled=text("isDisabled", "false").lower() == "true" or text("appliesForce", "true").lower() == "false",
            datafile=datafile, data_source_name=text("data_source_name", ""), line=line,
        ))  # fmt: skip
    if not forces:
        raise DataFormatError(source, lines.get(id(ext)), "ExternalForce", "no <ExternalForce> elements")
    resolved = None if datafile is None else os.fspath(pathlib.Path(source).resolve().parent / datafile)
    return ExternalLoadsFile(tuple(forces), resolved, source)


def read_external_loads(xml_path: str | os.PathLike[str]) -> dict[str, ExternalLoad]:
    """Read an OpenSim ExternalLoads ``.xml``: ``{applied_to_body: ExternalLoad}`` (one force per
    body; `read_external_loads_file` keeps several). **Raises:** `DataFormatError`."""
    parsed = read_external_loads_file(xml_path)
    out: dict[str, ExternalLoad] = {}
    for load in parsed.forces:
        if load.applied_to_body in out:
            raise DataFormatError(parsed.source, load.line, "applied_to_body", f"two ExternalForces act on {load.applied_to_body!r}")
        out[load.applied_to_body] = load
    return out


def identifier_columns(columns, identifier: str) -> list[int]:
    """Indices of the three columns an OpenSim identifier names: the labels that start with it
    (as OpenSim's ``Storage::getDataForIdentifier``), ordered x, y, z by their last letter when
    they end in x, y and z, else in file order. Fewer or more than three: an empty list."""
    found = [k for k, c in enumerate(columns) if identifier and c.startswith(identifier)]
    if len(found) != 3:
        return []
    ends = [columns[k][-1].lower() for k in found]
    if sorted(ends) == ["x", "y", "z"]:
        found = [found[ends.index(a)] for a in "xyz"]
    return found
