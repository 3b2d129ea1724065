"""XML parsing with the start line of every element, for error messages that point into the file."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from xml.parsers import expat

from .errors import DataFormatError


def parse_xml(path) -> tuple[str, ET.Element, dict[int, int]]:
    """(source, root, {id(element): start line}) from one expat pass and one ElementTree pass.

    **Raises:** `DataFormatError` naming the file and line for an empty, truncated, binary or
    otherwise not well-formed document.
    """
    source = os.fspath(path)
    with open(source, "rb") as fh:
        data = fh.read()
    if not data.strip():
        raise DataFormatError(source, 1, None, "empty file, expected an XML document")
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
    return source, root, {id(el): ln for el, ln in zip(root.iter(), starts)}


def element_path(element: ET.Element, parents: dict[int, ET.Element]) -> str:
    """Readable path of `element` from the root: tags, with the `name` attribute in brackets."""
    parts = []
    node: ET.Element | None = element
    while node is not None:
        name = node.get("name")
        parts.append(f"{node.tag}[{name}]" if name else node.tag)
        node = parents.get(id(node))
    return "/".join(reversed(parts))


def parent_map(root: ET.Element) -> dict[int, ET.Element]:
    """{id(child): parent} for every element under `root`."""
    return {id(child): parent for parent in root.iter() for child in parent}
