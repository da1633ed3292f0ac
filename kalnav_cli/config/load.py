"""Reading a config file (or the built-in default) and applying ``--set key.path=value`` overrides."""

import dataclasses
import os
import tomllib
from pathlib import Path

from kalnav_cli.config.model import OVERRIDE_SOURCE, Config
from kalnav_cli.config.toml_text import key_path
from kalnav_cli.config.validate import build_config, describe
from kalnav_cli.errors import ConfigError

#: The built-in default configuration: the sample vehicle of ``kalnav simulate``.
DEFAULT_CONFIG_PATH = Path(__file__).with_name("default.toml")

#: ``Config.source`` of the built-in default.
BUILTIN_SOURCE = "<built-in default>"


def load_config(path=None, overrides=()) -> Config:
    """Load, validate and complete a configuration.

    Parameters
    ----------
    path : str or Path or None
        TOML file; None reads :data:`DEFAULT_CONFIG_PATH`. Keys the file leaves out take the
        schema defaults (see ``configs/reference.toml``).
    overrides : iterable of str
        ``"key.path=value"`` strings applied in order after the file is validated. The value is
        parsed as a TOML value (``[1, 2, 3]``, ``true``, ``0.5``, ``"x"``), and taken as a bare
        string when that fails. Keys are TOML dotted keys, so a key containing a dot is quoted:
        ``inputs.dr.columns."encoder.v"=speed``. New tables are created as needed.

    Returns
    -------
    Config
        ``source`` is the path as given, or ``"<built-in default>"``; ``overrides`` holds each
        override's key path and text.

    Raises
    ------
    ConfigError
        ``"<source>: <key.path>: <problem>"``; errors of the file name the file, errors that
        appear only after the overrides are applied name ``--set``, and so does a key path given
        twice.
    """
    source = BUILTIN_SOURCE if path is None else os.fspath(path)
    document = read_toml(DEFAULT_CONFIG_PATH if path is None else path, source)
    config = build_config(document, source)
    overrides = tuple(overrides)
    if not overrides:
        return config
    given = {}
    for text in overrides:
        parts = apply_override(document, text)
        if parts in given:
            raise ConfigError(f"{OVERRIDE_SOURCE}: {key_path(parts)}: given twice ({given[parts]!r} and "
                              f"{text!r}); give each key once")
        given[parts] = text
    return dataclasses.replace(build_config(document, OVERRIDE_SOURCE), source=source,
                               overrides=tuple(given.items()))


def read_toml(path, source: str) -> dict:
    """Parse a UTF-8 TOML file; errors start with ``source``."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from exc
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: not UTF-8 text (byte {exc.start})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {exc}") from exc


def apply_override(document: dict, text: str) -> tuple:
    """Set the key of one ``"key.path=value"`` string in ``document`` (in place); returns the key
    path as a tuple of names."""
    key, equals, value = text.partition("=")
    if not equals:
        raise ConfigError(f"{OVERRIDE_SOURCE}: {text!r}: expected key.path=value")
    parts = _parse_key(key)
    node = document
    for depth, name in enumerate(parts[:-1], start=1):
        node = node.setdefault(name, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{OVERRIDE_SOURCE}: {key_path(parts[:depth])}: cannot set "
                              f"{key_path(parts)} inside {describe(node)}")
    node[parts[-1]] = _parse_value(value)
    return parts


def _parse_key(key: str) -> tuple:
    """A TOML dotted key -> tuple of names."""
    try:
        node = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        node = None
    parts = []
    while isinstance(node, dict) and len(node) == 1:
        name, node = next(iter(node.items()))
        parts.append(name)
    if type(node) is not int or not parts:
        raise ConfigError(f"{OVERRIDE_SOURCE}: {key.strip()!r}: not a TOML key path")
    return tuple(parts)


def _parse_value(text: str):
    """A TOML value, or the stripped text itself when it is not one."""
    try:
        parsed = tomllib.loads(f"value = {text}")
    except tomllib.TOMLDecodeError:
        return text.strip()
    return parsed["value"] if parsed.keys() == {"value"} else text.strip()
