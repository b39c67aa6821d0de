"""Declared, described, validated and live-applied node parameters (what `ros2 param set` talks to).

A node lists its parameters as `Spec`s (core.schema) and gives two functions: `build(values) -> settings`
raises ConfigError (one line) for a bad combination, `apply(settings)` makes valid settings take effect.
`LiveParameters` validates in the on-set callback (a rejected value keeps the old one and returns
the ConfigError text as the reason) and applies in the post-set callback.
"""
from typing import Any, Callable, Dict, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.schema import ARRAY, Spec, check_known, check_value


def descriptor(spec: Spec) -> ParameterDescriptor:
    """The ROS ParameterDescriptor of a Spec: description, read-only, range or choices."""
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.choices:
        d.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if spec.range is not None and isinstance(spec.default, bool):
        raise TypeError(f'{spec.name}: a range needs a numeric default')
    if spec.range is not None and isinstance(spec.default, int):
        low, high = (int(v) for v in spec.range)
        d.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
    elif spec.range is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.range[0]),
                                                     to_value=float(spec.range[1]), step=0.0)]
    return d


def ros_default(spec: Spec):
    """The default as rclpy declares it (an unset double array as its type)."""
    return Parameter.Type.DOUBLE_ARRAY if spec.default is ARRAY else spec.default


class LiveParameters:
    """Declares `specs` on `node`; keeps `values` (name -> value) and `settings` (the built object)."""

    def __init__(self, node, specs: Sequence[Spec], build: Callable[[Dict[str, Any]], Any],
                 apply: Callable[[Any], None], change_problem: Callable[[dict, dict], str] = None):
        self.specs = {s.name: s for s in specs}
        self._node, self._build, self._apply = node, build, apply
        self._change_problem = change_problem    # (values, changes) -> why a live set cannot take effect
        self.values: Dict[str, Any] = declare(node, specs)
        self.settings = build(dict(self.values))
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._applied)

    def _changes(self, parameters) -> Dict[str, Any]:
        """The changes of a set, with the parameters it resets (Spec.reset_by) back at their default."""
        changes = {p.name: plain(p.value) for p in parameters if p.name in self.specs}
        for spec in self.specs.values():
            if spec.name not in changes and any(name in changes for name in spec.reset_by) and \
                    self.values[spec.name]:
                changes[spec.name] = []
        return changes

    def _validate(self, parameters) -> SetParametersResult:
        changes = self._changes(parameters)
        if not changes:  # not ours: accept
            return SetParametersResult(successful=True)
        try:
            for name, value in changes.items():
                check_declared(self.specs[name], value)
            self._build({**self.values, **changes})
            problem = self._change_problem(self.values, changes) if self._change_problem else ''
            if problem:
                raise ConfigError(problem)
        except ConfigError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _applied(self, parameters) -> None:
        changes = self._changes(parameters)
        if changes:
            reset = [name for name in changes if name not in {p.name for p in parameters}]
            self.values.update(changes)
            self.settings = self._build(dict(self.values))
            self._apply(self.settings)
            if reset:    # make the parameter server show the reset values too
                self._node.set_parameters([Parameter(name, Parameter.Type.DOUBLE_ARRAY, [])
                                           for name in reset])


def declare(node, specs: Sequence[Spec]) -> Dict[str, Any]:
    """Declare the parameters (overrides from --ros-args apply); name -> value, ConfigError if one is bad
    or an override names a parameter no node declares (rclpy would ignore it silently)."""
    try:
        declared = node.declare_parameters('', [(s.name, ros_default(s), descriptor(s)) for s in specs])
    except (InvalidParameterValueException, InvalidParameterTypeException) as error:
        raise ConfigError(one_line(error)) from None
    values = {p.name: plain(p.value) for p in declared}
    for spec in specs:
        check_declared(spec, values[spec.name])
    check_known(getattr(node, '_parameter_overrides', {}), [s.name for s in specs] +
                [name for name in getattr(node, '_parameters', {})])
    return values


def check_declared(spec: Spec, value) -> None:
    """core.schema.check_value of a declared value; None is an unset array (ARRAY), which passes."""
    if value is not None:
        check_value(spec, value)


def plain(value):
    """Parameter values as plain Python (arrays become lists)."""
    return list(value) if hasattr(value, '__len__') and not isinstance(value, str) else value


def one_line(error: Exception) -> str:
    return ' '.join(str(error).split())
