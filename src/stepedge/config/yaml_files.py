"""Strict reading of YAML configuration files: a duplicate key, a syntax error or a file that is no mapping
raises :class:`~stepedge.config.errors.ConfigError` naming the file, the line and the column."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from stepedge.config.deprecated import translate_renamed_keys
from stepedge.config.errors import ConfigError

__all__ = ["UniqueKeyLoader", "load_yaml_text", "load_yaml_file", "CONFIG_SUFFIXES", "check_config_file"]


class UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a mapping that holds a key twice (the safe loader keeps the last
    one silently, which drops a whole block written twice)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        self.flatten_mapping(node)  # resolves merge keys (<<) first, as the safe loader does
        seen: dict[Any, yaml.Mark] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key: the safe loader reports it
                break
            if first is not None:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first on line {first.line + 1})", key_node.start_mark
                )
            seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)


def _yaml_problem(source: str, exc: yaml.YAMLError) -> str:
    """``file:line:column: problem`` of a YAML error (line and column 1-based)."""
    if isinstance(exc, yaml.MarkedYAMLError) and exc.problem_mark is not None:
        mark = exc.problem_mark
        problem = exc.problem or str(exc)
        context = ""
        if exc.context:
            where = (
                f" on line {exc.context_mark.line + 1}"
                if exc.context_mark is not None and exc.context_mark.line != mark.line
                else ""
            )
            context = f" ({exc.context}{where})"
        return f"{source}:{mark.line + 1}:{mark.column + 1}: {problem}{context}"
    return f"{source}: {exc}"


def load_yaml_text(text: str, source: str) -> Any:
    """Parse YAML with :class:`UniqueKeyLoader`; a syntax error or a duplicate key raises
    :class:`ConfigError` as ``source:line:column: problem``."""
    try:
        return yaml.load(text, Loader=UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as exc:
        raise ConfigError(_yaml_problem(source, exc)) from None


def load_yaml_file(path: str | Path, what: str = "YAML file") -> Any:
    """Read a YAML file with :func:`load_yaml_text`; a missing or unreadable file raises
    :class:`ConfigError` naming it."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory, not a {what}")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the {what} ({exc})") from None
    return load_yaml_text(text, str(path))


#: Configuration files are YAML (or JSON, which is YAML); a name with another suffix, or one in the
#: workflow's results, is most likely a target that ``--configfile`` (which takes every argument up to
#: the next option) swallowed.
CONFIG_SUFFIXES = (".yaml", ".yml", ".json")


def check_config_file(path: str | Path) -> dict[str, Any]:
    """One configuration file given to the workflow (``configfile:`` or ``--configfile``), read strictly:
    it must exist, parse (syntax errors and duplicate keys name the line) and hold a mapping. A name
    that looks like a workflow target gets a hint that ``--configfile`` swallowed it. Returns the mapping
    with renamed keys under their new names, warning with the file's name
    (:func:`stepedge.config.deprecated.translate_renamed_keys`)."""
    path = Path(path)
    hint = ""
    if path.suffix.lower() not in CONFIG_SUFFIXES or "results" in path.parts:
        hint = (
            "; it looks like a target that --configfile took as a configuration file (--configfile takes "
            "every argument up to the next option): put targets before --configfile, or after --"
        )
    try:
        data = load_yaml_file(path, "configuration file")
    except ConfigError as exc:
        raise ConfigError(f"{exc}{hint}") from None
    if hint:
        raise ConfigError(f"{path}: not a configuration file{hint}")
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of configuration keys, got a {type(data).__name__}")
    return translate_renamed_keys(data, str(path))
