"""ROS parameters of the block nodes <-> the model's parameter tree (no physiology here).

Every block node declares

- ``preset`` (string): a preset name of config/presets.yaml, or a model parameter YAML file;
- ``params_file`` (string): a model parameter YAML file; when set it is used instead of
  ``preset`` (such a file can name its own base preset);
- ``scenario_file`` (string): a scenario name of config/scenarios/ or a YAML path;
- ``<group>.<field>`` for every field of the parameter groups the block reads, as a double (or
  double array for tables), read-only except the RUNTIME ones of copd_twin.model.retune, declared with the value of the chosen preset as default
  so that ``ros2 param get`` shows what the node runs with.

The node builds its ``Params`` from ``params_file`` or ``preset``, then applies every
``<group>.<field>`` ROS parameter that differs from it (validated by
:func:`copd_twin.model.config.apply_overrides`). So a ROS parameter YAML of the standard form::

    /**:
      ros__parameters:
        preset: emphysema
        lungs:
          R: 1.2

changes only what it lists. Integers are accepted where doubles are declared (``R: 1``).
"""

from __future__ import annotations

import inspect
import math
import re

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter

from ..model.config import ConfigError, apply_overrides, load_params, load_scenario
from ..model.retune import RUNTIME
from ..model.params import BOUNDS, GROUPS


def param_groups(block_cls) -> tuple:
    """The parameter groups a block reads (``Block.param_groups``), numerics always included."""
    groups = tuple(block_cls.param_groups)
    return groups + (("numerics",) if "numerics" not in groups else ())


_FIELD_COMMENT = re.compile(r"^\s+(\w+):\s*[\w\[\], ]+=.*?#\s*(.+)$")


def field_docs(group: str) -> dict:
    """field -> its comment in params.py ('mmHg s/L, airway resistance'), where there is one."""
    try:
        source = inspect.getsource(GROUPS[group])
    except (OSError, TypeError):
        return {}
    return {m.group(1): m.group(2).strip() for m in map(_FIELD_COMMENT.match,
                                                        source.splitlines()) if m}


def _descriptor(name: str, ptype: int, description: str, bounds=None) -> ParameterDescriptor:
    # the parameters a fit may update in a running twin are writable (BlockNode applies them
    # between windows); all others are fixed for the run
    d = ParameterDescriptor(name=name, type=ptype, description=description,
                            read_only=name not in RUNTIME)
    if bounds is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(bounds[0]),
                                                     to_value=float(bounds[1]), step=0.0)]
    return d


def _coerce_int_override(node, name: str, array: bool) -> None:
    """Accept ``R: 1`` for a double parameter (rclpy would refuse the integer)."""
    overrides = getattr(node, "_parameter_overrides", {})
    p = overrides.get(name)
    if p is None:
        return
    if not array and p.type_ == Parameter.Type.INTEGER:
        overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(p.value))
    elif array and p.type_ == Parameter.Type.INTEGER_ARRAY:
        overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY,
                                    [float(v) for v in p.value])


def _override_text(node, name: str) -> str:
    p = getattr(node, "_parameter_overrides", {}).get(name)
    return "?" if p is None else f"{p.value!r} ({p.type_.name.lower()})"


def declare(node, name: str, default, description: str, ptype: int, bounds=None,
            array: bool = False):
    """Declare one read-only parameter; a bad override raises a one-line ConfigError."""
    if ptype in (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY):
        _coerce_int_override(node, name, array)
    try:
        return node.declare_parameter(name, default,
                                      _descriptor(name, ptype, description, bounds)).value
    except InvalidParameterTypeException:
        kind = {ParameterType.PARAMETER_DOUBLE: "a number",
                ParameterType.PARAMETER_DOUBLE_ARRAY: "a list of numbers",
                ParameterType.PARAMETER_STRING: "a string",
                ParameterType.PARAMETER_BOOL: "true or false",
                ParameterType.PARAMETER_STRING_ARRAY: "a list of strings"}.get(ptype, "?")
        raise ConfigError(f"parameter {name}: expected {kind}, got "
                          f"{_override_text(node, name)}") from None
    except InvalidParameterValueException:
        lo, hi = (bounds[0], bounds[1]) if bounds else (-math.inf, math.inf)
        raise ConfigError(f"parameter {name} = {_override_text(node, name)} is outside the "
                          f"allowed range [{lo:g}, {hi:g}]") from None


def declare_string(node, name: str, default: str, description: str) -> str:
    return declare(node, name, default, description, ParameterType.PARAMETER_STRING)


def declare_double(node, name: str, default: float, description: str, bounds=None) -> float:
    value = declare(node, name, float(default), description, ParameterType.PARAMETER_DOUBLE,
                    bounds)
    if not math.isfinite(value):
        raise ConfigError(f"parameter {name}: must be finite, got {value!r}")
    return value


def declare_model_parameters(node, groups: tuple):
    """Declare preset / params_file / scenario_file and the model parameters of ``groups``;
    return (Params, Scenario) with the ROS-parameter overrides applied."""
    preset = declare_string(node, "preset", "healthy",
                            "parameter preset (name in config/presets.yaml) or a YAML file")
    params_file = declare_string(node, "params_file", "",
                                 "model parameter YAML file; used instead of preset if set")
    scenario_file = declare_string(node, "scenario_file", "",
                                   "scenario name (config/scenarios/) or YAML file; "
                                   "empty = rest")
    spec = params_file or preset
    base = load_params(spec)
    overrides = {}
    for group in groups:
        docs = field_docs(group)
        values = getattr(base, group)
        for field in GROUPS[group]._fields:
            name = f"{group}.{field}"
            value = getattr(values, field)
            doc = docs.get(field, field)
            description = f"{doc} (model parameter {name}; default from '{spec}')"
            if isinstance(value, tuple):
                got = tuple(declare(node, name, [float(v) for v in value], description,
                                    ParameterType.PARAMETER_DOUBLE_ARRAY, array=True))
            else:
                got = declare_double(node, name, value, description,
                                     BOUNDS.get(group, {}).get(field))
            if got != value:
                overrides.setdefault(group, {})[field] = list(got) if isinstance(got, tuple) \
                    else got
    params = apply_overrides(base, overrides, "ROS parameters") if overrides else base
    return params, load_scenario(scenario_file or None)


def config_template(block_cls) -> str:
    """The text of config/<block>.yaml: a ROS parameter file of the block node, with the
    node's own parameters set and every model parameter listed (commented out) with its
    healthy default, so that uncommenting a line overrides that one value."""
    from ..model.params import Params
    base = Params()
    lines = [f"# ROS parameters of the {block_cls.name} node (copd-twin-{block_cls.name}).",
             "# `copd-twin launch` passes this file first, then its own options (which win",
             "# for preset / scenario_file / numerics.window). Model parameters left commented",
             "# out take their value from the preset; uncomment a line to override it.",
             "/**:", "  ros__parameters:",
             "    preset: healthy        # preset name (config/presets.yaml) or model YAML",
             "    params_file: \"\"        # model parameter YAML, used instead of preset if set",
             "    scenario_file: \"\"      # scenario name or YAML; empty = rest"]
    for group in param_groups(block_cls):
        docs = field_docs(group)
        lines.append(f"    # {group}:")
        for field, value in getattr(base, group)._asdict().items():
            text = f"[{', '.join(repr(float(v)) for v in value)}]" if isinstance(value, tuple) \
                else repr(float(value))
            doc = f"  # {docs[field]}" if field in docs else ""
            lines.append(f"    #   {field}: {text}{doc}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    # python -m copd_twin.nodes.parameters: (re)write config/<block>.yaml for the four blocks
    from ..model.config import config_dir
    from .protocol import block_classes
    for name, cls in block_classes().items():
        path = config_dir() / f"{name}.yaml"
        path.write_text(config_template(cls))
        print(f"wrote {path}")
