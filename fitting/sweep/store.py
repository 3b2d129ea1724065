"""The record of a sweep's output folder (sweep_meta.json), so that no folder mixes two sweeps.

- One folder, one sweep: `DIR/sweep_meta.json` records the configuration (`sweep_config`: the
  model's digest, the design variables, the design values' digest, the analysis and metrics
  options) and its sha256 fingerprint. A sweep of another configuration is refused there, with
  the keys that changed (`check_folder`); `chunk`, devices, plots and `[optimize]` are not part
  of it, since they do not change a row.
- The record is rewritten atomically (`jaxmbd.files`); the table itself is `table`'s, the
  one writer per folder `lock`'s.
"""

import dataclasses
import hashlib
import json
import pathlib
import re

import jax
import numpy as np

from jaxmbd import ModelError
from jaxmbd.files import write_atomic

from .table import tables

META_NAME = "sweep_meta.json"
FORMAT = 1
_LONG = 8  # numeric sequences longer than this (motion samples, tracking data) are stored as digests


# the configuration ----------------------------------------------------------------------------------
def _digest(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p if isinstance(p, bytes) else str(p).encode())
    return h.hexdigest()


def model_digest(model) -> str:
    """sha256 of a model's structure and every leaf's dtype, shape and bytes."""
    leaves, treedef = jax.tree_util.tree_flatten(model)
    parts = [re.sub(r" at 0x[0-9a-f]+", "", str(treedef))]  # a static callable's address varies
    for x in leaves:
        a = np.asarray(x)
        parts += [a.dtype.str, a.shape, a.tobytes()] if a.dtype != object else [repr(x)]
    return _digest(*parts)


def _canonical(x):
    """JSON-ready and exact: dataclasses as dicts, numbers as float, long numeric sequences as digests."""
    if dataclasses.is_dataclass(x):
        return {f.name: _canonical(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, (list, tuple, np.ndarray)):
        if len(x) > _LONG and all(isinstance(v, (int, float, np.number)) for v in x):
            a = np.asarray(x, float)
            return {"n": len(a), "sha256": _digest(a.tobytes())}
        return [_canonical(v) for v in x]
    if isinstance(x, (bool, str)) or x is None:
        return x
    if isinstance(x, (int, float, np.number)):
        return float(x)
    return repr(x)


def sweep_config(model, design, values, analysis, metrics) -> dict:
    """The canonical configuration of a sweep (what its rows depend on), JSON-ready."""
    values = np.ascontiguousarray(values, float)
    return {
        "model": model_digest(model),
        "design": [_canonical(v) for v in design.variables],
        "values": {"n": len(values), "sha256": _digest(values.shape, values.tobytes())},
        "analysis": _canonical(analysis),
        "metrics": _canonical(metrics),
    }


def fingerprint(config) -> str:
    """sha256 of the canonical JSON of a `sweep_config`."""
    return _digest(json.dumps(config, sort_keys=True, separators=(",", ":")))


def _flat(x, key=""):
    if isinstance(x, dict) and "sha256" not in x:
        return {k: v for name, item in x.items() for k, v in _flat(item, f"{key}.{name}" if key else name).items()}
    if isinstance(x, list):
        return {k: v for i, item in enumerate(x) for k, v in _flat(item, f"{key}[{i}]").items()}
    return {key: x}


_ABSENT = object()


def _shown(v):
    if isinstance(v, dict):
        return f"{int(v['n'])} values (sha256 {v['sha256'][:10]})"
    if isinstance(v, str) and re.fullmatch(r"[0-9a-f]{64}", v):
        return f"sha256 {v[:10]}"
    return "(absent)" if v is _ABSENT else repr(v)


def changes(old, new, most=6) -> str:
    """What differs between two `sweep_config`s, as "key: old -> new; ..." (dotted keys)."""
    a, b = _flat(old), _flat(new)
    keys = [k for k in dict.fromkeys([*a, *b]) if json.dumps(a.get(k)) != json.dumps(b.get(k)) or (k in a) != (k in b)]
    text = "; ".join(f"{k}: {_shown(a.get(k, _ABSENT))} -> {_shown(b.get(k, _ABSENT))}" for k in keys[:most])
    more = f"; and {len(keys) - most} more" if len(keys) > most else ""
    return (text + more) or "the configuration's fingerprint differs"


# the folder's record ---------------------------------------------------------------------------------
def read_meta(out):
    """The folder's `sweep_meta.json` as a dict, or None where there is none."""
    path = pathlib.Path(out) / META_NAME
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (ValueError, UnicodeDecodeError) as e:
        raise ModelError(f"{path}: not a sweep record ({e}); use another --out or delete the folder") from None
    if not isinstance(meta, dict) or "fingerprint" not in meta:
        raise ModelError(f"{path}: not a sweep record (no fingerprint); use another --out or delete the folder")
    return meta


def check_folder(out, config, columns, resume):
    """Refuse `out` where it holds a sweep of another configuration (or a table of unknown
    origin), then record `config` in `out`/sweep_meta.json. **Raises** `ModelError` naming the
    configuration keys that changed."""
    out = pathlib.Path(out)
    meta, found = read_meta(out), tables(out)
    if meta is None and found:
        raise ModelError(f"{out} holds {found[0].name} but no {META_NAME}, so the configuration that wrote it is "
                         "unknown; use another --out or delete the folder")
    if meta is not None and found and meta["fingerprint"] != fingerprint(config):
        what = changes(meta.get("config", {}), config)
        if resume:
            raise ModelError(f"{out}: cannot resume, the configuration changed ({what}); use another --out, "
                             "or delete the folder to start over")
        raise ModelError(f"{out} already holds a sweep of another configuration ({what}); use another --out "
                         "or delete the folder")
    if meta is None or meta["fingerprint"] != fingerprint(config) or meta.get("columns") != list(columns):
        record = {"format": FORMAT, "fingerprint": fingerprint(config), "columns": list(columns), "config": config}
        write_atomic(out / META_NAME, json.dumps(record, indent=1, sort_keys=True) + "\n")


def check_recorded(out, config, what):
    """Refuse to use the table in `out` unless it was written by the configuration `config`."""
    meta = read_meta(out)
    if meta is None:
        raise ModelError(f"{what}: {out} has no {META_NAME}; run the sweep there first")
    if meta["fingerprint"] != fingerprint(config):
        raise ModelError(f"{what}: the sweep in {out} has another configuration ({changes(meta.get('config', {}), config)})")
