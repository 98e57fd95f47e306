"""Reading the YAML files users edit (hand configs, object files, env overrides)."""

from __future__ import annotations

from pathlib import Path

import yaml

from .errors import InputError, one_line


def read_yaml_mapping(path: str | Path, empty_ok: bool = False) -> dict:
    """A YAML file whose top level is a mapping; any problem -> one-line InputError naming the file.
    With ``empty_ok`` an empty file reads as ``{}``."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, None, "is a folder; expected a YAML file")
    if not path.is_file():
        raise InputError(path, None, "file not found")
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InputError(path, None, "is not a text file (not UTF-8); expected a YAML file") from None
    except yaml.YAMLError as e:
        raise InputError(path, None, f"not valid YAML: {one_line(e)}") from None
    if raw is None and empty_ok:
        return {}
    if not isinstance(raw, dict):
        raise InputError(path, None, "expected a mapping at the top level")
    return raw
