"""The model and file readers that the fitting layer's TOML configurations share (`jaxmbd sweep
CONFIG.toml` and `jaxmbd fit CONFIG.toml`): the model a config names (`model_from_spec`), the
force elements its `[[force]]` tables add (`add_forces`) and the TOML file itself
(`read_config`), each error a `ConfigurationError` naming the file or table."""

import os
import pathlib
import tomllib
from collections.abc import Mapping, Sequence
from typing import Any

from jaxmbd import ConfigurationError, Model, ModelBuilder
from jaxmbd.io import load_model
from jaxmbd.io.toml_model import zoo_names, zoo_path

FORCE_TYPES = ("spring_damper", "rotational_spring_damper")


def model_from_spec(spec: str, folder: pathlib.Path) -> Model:
    """The model a config names: a model file (relative to `folder`, the config's folder) or
    a zoo name (`jaxmbd.models.ZOO`, with or without ".toml")."""
    path = pathlib.Path(spec)
    if not path.is_absolute() and (folder / path).exists():
        path = folder / path
    if not path.exists():
        if spec.removesuffix(".toml") not in zoo_names():
            raise ConfigurationError(f"{spec}: no such model file, nor a zoo model of that name; zoo models are {zoo_names()}")
        path = zoo_path(spec)
    return load_model(path)


def add_forces(model: Model, forces: Sequence[Mapping[str, Any]], where: str = "[[force]]") -> Model:
    """`model` with force elements added: each a dict with `type` in FORCE_TYPES and the
    `ModelBuilder` method's keyword arguments (bodies by name, points in body frames)."""
    if not forces:
        return model
    helper = ModelBuilder()
    for name in model.body_names:
        helper.body(name, 1.0, 1.0, (0.0, 0.0, 0.0))
    for spec in forces:
        spec = dict(spec)
        kind = spec.pop("type", None)
        if kind not in FORCE_TYPES:
            raise ConfigurationError(f"{where}: type must be one of {FORCE_TYPES}, got {kind!r}")
        try:
            getattr(helper, kind)(**spec)
        except TypeError as e:
            raise ConfigurationError(f"{where}: {e}") from None
    return model.replace(forces=tuple(model.forces) + tuple(helper.build().forces))


def read_config(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The config file as a dict (TOML errors as ConfigurationError)."""
    with open(path, "rb") as f:
        try:
            return tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise ConfigurationError(f"{path}: {e}") from None
