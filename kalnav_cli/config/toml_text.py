"""Writing TOML text: keys, key paths, values and whole documents (tomllib only reads).

Only the value types a validated config holds are written: bool, int, finite float, str, and
lists of those; tables are nested dicts.
"""

import re

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")

_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string, with quotes, backslashes and control characters escaped."""
    out = []
    for char in text:
        if char in _ESCAPES:
            out.append(_ESCAPES[char])
        elif ord(char) < 0x20 or ord(char) == 0x7F:
            out.append(f"\\u{ord(char):04X}")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'


def toml_key(name: str) -> str:
    """One key: bare when it consists of letters, digits, '_' and '-', else quoted."""
    return name if _BARE_KEY.fullmatch(name) else toml_string(name)


def key_path(parts) -> str:
    """A dotted key path for messages and table headers; int parts are array indices ``[i]``.

    >>> key_path(("inputs", "dr", "columns", "enc.v"))
    'inputs.dr.columns."enc.v"'
    >>> key_path(("sensors", "gps", "sigma_m", 1))
    'sensors.gps.sigma_m[1]'
    """
    text = ""
    for part in parts:
        if isinstance(part, int):
            text += f"[{part}]"
        else:
            text += ("." if text else "") + toml_key(part)
    return text


def toml_value(value) -> str:
    """A scalar or array as TOML text (floats by ``repr``, which round-trips exactly)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(item) for item in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _no_comments(parts: tuple) -> tuple:
    return ()


def dump_toml(document: dict, comments=_no_comments, header=(), footer=()) -> str:
    """Write a nested dict as TOML text, scalars of a table before its sub-tables.

    Parameters
    ----------
    document : dict
        Nested plain dict; dict values are tables, anything else a key.
    comments : callable
        ``comments(parts) -> sequence of str``: comment lines written above the key or table
        header at key path ``parts`` (a tuple of names).
    header, footer : sequence of str
        Comment lines at the start and the end of the text.

    Returns
    -------
    str
        TOML text ending in one newline. Empty tables are left out (they read back as absent),
        and a table holding only sub-tables gets no header line.
    """
    lines = [_comment(line) for line in header]
    _dump_table(document, (), comments, lines)
    if footer:
        lines += [""] + [_comment(line) for line in footer]
    return "\n".join(lines).strip("\n") + "\n"


def _comment(line: str) -> str:
    return f"# {line}".rstrip()


def _dump_table(table: dict, parts: tuple, comments, lines: list) -> None:
    keys = [name for name, value in table.items() if not isinstance(value, dict)]
    subtables = [name for name, value in table.items() if isinstance(value, dict) and value]
    if parts:
        notes = [_comment(line) for line in comments(parts)]
        if keys or notes:
            lines.append("")
        lines += notes
        if keys:
            lines.append(f"[{key_path(parts)}]")
    for name in keys:
        lines += [_comment(line) for line in comments(parts + (name,))]
        lines.append(f"{toml_key(name)} = {toml_value(table[name])}")
    for name in subtables:
        _dump_table(table[name], parts + (name,), comments, lines)
