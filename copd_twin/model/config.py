"""Load, validate and save parameters and scenarios as YAML (files under ``config/``).

A parameter file holds group -> field -> value overrides on top of the healthy defaults, and
may name a base preset: ``preset: emphysema``. Presets are listed in ``config/presets.yaml``.
Anything wrong (unknown group or key, a value that is not a finite number, out of its range)
raises :class:`ConfigError` with one line naming the file, the key and the allowed range.
"""

from __future__ import annotations

import codecs
import os
import sys
from pathlib import Path

import yaml

from .params import BOUNDS, GROUPS, PLAUSIBLE_FACTOR, Params, relation_errors
from .params import finite_number as params_finite_number
from .scenario import Scenario


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names file, key and allowed values."""


def share_dirs(package: str) -> list:
    """Where ``share/<package>`` may be installed, most specific first: beside the installed
    ``copd_twin`` itself (``pip install --target T`` puts it in ``T/share``, a prefix install in
    ``<prefix>/share``), the colcon/ament prefixes of ``AMENT_PREFIX_PATH``, ``sys.prefix``."""
    site = Path(__file__).resolve().parents[2]           # the folder holding copd_twin/
    prefixes = [site, site.parents[2]] if len(site.parents) > 2 else [site]
    prefixes += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return [p / "share" / package for p in prefixes]


def config_dir() -> Path:
    """The ``config/`` folder: in the source tree (a checkout, an editable install), else the
    installed ``share/copd_twin/config`` (see :func:`share_dirs`)."""
    candidates = [Path(__file__).resolve().parents[2] / "config"]
    candidates += [d / "config" for d in share_dirs("copd_twin")]
    for d in candidates:
        if (d / "presets.yaml").is_file():
            return d
    raise ConfigError("no config folder found (looked in "
                      + ", ".join(str(d) for d in candidates) + ")")


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice in one mapping (plain YAML keeps the last
    silently, so a pasted second ``lungs:`` block would drop the first without a word)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if not isinstance(key, (str, int, float, bool)) or key is None:
                continue                  # merge keys, odd keys: left to SafeLoader's rules
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} appears twice", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


# byte-order marks of the Unicode text an editor, a spreadsheet or iconv writes (UTF-32's
# first: its little-endian mark starts with UTF-16's)
BOMS = ((codecs.BOM_UTF32_LE, "utf-32"), (codecs.BOM_UTF32_BE, "utf-32"),
        (codecs.BOM_UTF8, "utf-8-sig"), (codecs.BOM_UTF16_LE, "utf-16"),
        (codecs.BOM_UTF16_BE, "utf-16"))


def bom_encoding(raw: bytes) -> str | None:
    """The codec named by the byte-order mark ``raw`` starts with (None: no mark)."""
    return next((codec for bom, codec in BOMS if raw.startswith(bom)), None)


def _yaml_text(raw: bytes, path) -> str:
    """A YAML file's text: UTF-8, or UTF-16/32 by their byte-order marks."""
    codec = bom_encoding(raw) or "utf-8"
    try:
        return raw.decode(codec)
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not {codec.upper()} text (byte {e.start}); save the "
                          "file as UTF-8") from None


def load_yaml_text(text: str, source) -> object:
    """Parsed YAML of ``text`` (duplicate keys refused); ConfigError naming ``source``."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f", line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{source}: invalid YAML ({str(e).splitlines()[0]}{at})") from None


def read_yaml_file(path) -> object:
    """Any YAML document of the file ``path``; ConfigError (one line, the file named) if it
    cannot be read, decoded or parsed."""
    try:
        raw = Path(path).read_bytes()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read ({e.strerror})") from None
    return load_yaml_text(_yaml_text(raw, path), path)


def _read_yaml(path: Path) -> dict:
    data = read_yaml_file(path)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


def presets() -> dict:
    """Preset name -> overrides, from config/presets.yaml."""
    return _read_yaml(config_dir() / "presets.yaml")


def finite_number(value, where: str) -> float:
    """:func:`.params.finite_number`, its error a ConfigError."""
    try:
        return params_finite_number(value, where)
    except ValueError as e:
        raise ConfigError(str(e)) from None


def apply_overrides(params: Params, overrides: dict, source: str = "overrides") -> Params:
    """Validated copy of ``params`` with {group: {field: value}} applied."""
    changes = {}
    for group, fields in overrides.items():
        if group not in GROUPS:
            raise ConfigError(f"{source}: unknown group '{group}' (known: {', '.join(GROUPS)})")
        if not isinstance(fields, dict):
            raise ConfigError(f"{source}: '{group}' must map field names to values")
        cls = GROUPS[group]
        for key, value in fields.items():
            where = f"{source}: {group}.{key}"
            if key not in cls._fields:
                raise ConfigError(f"{where} is not a parameter (known in {group}: "
                                  f"{', '.join(cls._fields)})")
            default = getattr(cls(), key)
            if isinstance(default, tuple):
                if not isinstance(value, (list, tuple)) or len(value) != len(default):
                    raise ConfigError(f"{where}: expected a list of {len(default)} numbers")
                value = tuple(finite_number(v, where) for v in value)
            else:
                value = finite_number(value, where)
                if default and abs(value) > PLAUSIBLE_FACTOR * abs(default):
                    raise ConfigError(f"{where} = {value:g} is implausible: more than "
                                      f"{PLAUSIBLE_FACTOR:g} times its default {default:g}")
                bound = BOUNDS.get(group, {}).get(key)
                if bound is not None and not bound.admits(value):
                    why = " (it divides: 0 is not a value)" if bound.open_lo and \
                        value == bound.lo else ""
                    raise ConfigError(f"{where} = {value:g} is outside the allowed range "
                                      f"{bound.text()}{why}")
            changes.setdefault(group, {})[key] = value
    out = params.replace(**changes)
    broken = relation_errors(out)
    if broken:
        raise ConfigError(f"{source}: {broken[0]}")
    return out


def preset_params(name: str) -> Params:
    table = presets()
    if name not in table:
        raise ConfigError(f"unknown preset '{name}' (valid: {', '.join(sorted(table))})")
    return apply_overrides(Params(), table[name] or {}, f"preset {name}")


def load_params(spec: str | None = None) -> Params:
    """Params from a preset name, a YAML file path, or None (healthy)."""
    if spec is None or spec == "":
        return Params()
    path = Path(spec)
    if path.suffix in (".yaml", ".yml") or path.exists():
        data = _read_yaml(path)
        base = data.pop("preset", "healthy")
        if not isinstance(base, str):
            raise ConfigError(f"{path}: preset must be a preset name")
        return apply_overrides(preset_params(base), data, str(path))
    return preset_params(spec)


def save_params(params: Params, path: str | Path) -> None:
    """Write every parameter (a complete, loadable file)."""
    data = {g: {k: (list(v) if isinstance(v, tuple) else v) for k, v in fields.items()}
            for g, fields in params.to_dict().items()}
    with open(path, "w") as f:
        yaml.safe_dump(data, f, sort_keys=False)


def load_scenario(spec: str | None = None) -> Scenario:
    """Scenario from a name in config/scenarios/, a YAML path, or None (rest, 700 s)."""
    if spec is None or spec == "":
        return Scenario()
    path = Path(spec)
    if not (path.suffix in (".yaml", ".yml") or path.exists()):
        path = config_dir() / "scenarios" / f"{spec}.yaml"
        if not path.exists():
            names = sorted(p.stem for p in (config_dir() / "scenarios").glob("*.yaml"))
            raise ConfigError(f"unknown scenario '{spec}' (valid: {', '.join(names)})")
    try:
        return Scenario.from_dict(_read_yaml(path))
    except (TypeError, ValueError) as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"{path}: {e}") from None


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    with open(path, "w") as f:
        yaml.safe_dump(scenario.to_dict(), f, sort_keys=False)
