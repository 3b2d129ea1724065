"""OpenSim ``InverseDynamicsTool`` setup files (``Setup_ID.xml``), read as OpenSim reads them.

File names are resolved against the setup file's folder (OpenSim changes to that folder before
it opens them); an absolute name stays as it is.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib

from ._xml import parse_xml
from .errors import DataFormatError


@dataclasses.dataclass(frozen=True)
class InverseDynamicsSetup:
    """What an ``InverseDynamicsTool`` setup asks for.

    ``model_file``, ``coordinates_file``, ``external_loads_file`` (resolved paths, or None when
    the element is empty), ``time_range`` (t0, t1) s (``-inf, inf`` when absent),
    ``cutoff_hz`` (``lowpass_cutoff_frequency_for_coordinates``; negative: no filter, OpenSim's
    default -1), ``coordinates_in_degrees`` (True/False, or None when absent),
    ``forces_to_exclude`` (names or groups such as ``Muscles``), ``results_directory`` and
    ``output_gen_force_file`` (as written), ``source`` (the setup file).
    """

    model_file: str | None
    coordinates_file: str | None
    external_loads_file: str | None
    time_range: tuple[float, float]
    cutoff_hz: float
    coordinates_in_degrees: bool | None
    forces_to_exclude: tuple[str, ...]
    results_directory: str
    output_gen_force_file: str
    source: str


def _resolve(folder: pathlib.Path, name: str) -> str | None:
    if not name or name == "Unassigned":
        return None
    path = pathlib.Path(name)
    return os.fspath(path if path.is_absolute() else folder / path)


def read_inverse_dynamics_setup(path: str | os.PathLike[str]) -> InverseDynamicsSetup:
    """Read an OpenSim ``InverseDynamicsTool`` setup file.

    **Raises:** `DataFormatError` naming the file, line and element for XML that does not parse,
    a document without ``<InverseDynamicsTool>``, or a time range or cut-off that is not a number.
    """
    source, root, lines = parse_xml(path)
    tool = root if root.tag == "InverseDynamicsTool" else root.find(".//InverseDynamicsTool")
    if tool is None:
        raise DataFormatError(source, lines.get(id(root)), "InverseDynamicsTool", "no <InverseDynamicsTool> element")
    folder = pathlib.Path(source).resolve().parent

    def text(tag):
        el = tool.find(tag)
        return "" if el is None or el.text is None else el.text.strip()

    def numbers(tag, n, default):
        raw = text(tag)
        if not raw:
            return default
        try:
            values = tuple(float(v) for v in raw.split())
        except ValueError:
            raise DataFormatError(source, lines.get(id(tool.find(tag))), tag, f"{raw[:60]!r} is not a number") from None
        if len(values) != n or any(math.isnan(v) for v in values):
            raise DataFormatError(source, lines.get(id(tool.find(tag))), tag, f"expected {n} numbers, got {raw[:60]!r}")
        return values

    degrees = text("coordinates_in_degrees").lower()
    if degrees not in ("", "true", "false"):
        raise DataFormatError(source, lines.get(id(tool.find("coordinates_in_degrees"))), "coordinates_in_degrees", f"{degrees!r} is not true or false")
    t0, t1 = numbers("time_range", 2, (-math.inf, math.inf))
    return InverseDynamicsSetup(
        model_file=_resolve(folder, text("model_file")),
        coordinates_file=_resolve(folder, text("coordinates_file")),
        external_loads_file=_resolve(folder, text("external_loads_file")),
        time_range=(t0, t1),
        cutoff_hz=numbers("lowpass_cutoff_frequency_for_coordinates", 1, (-1.0,))[0],
        coordinates_in_degrees=None if not degrees else degrees == "true",
        forces_to_exclude=tuple(text("forces_to_exclude").split()),
        results_directory=text("results_directory"),
        output_gen_force_file=text("output_gen_force_file"),
        source=source,
    )
