"""
The schema of one tunable: `ParamSpec` (name, type, unit, range or choices, read-only).

Every node parameter and every `BalanceLoop` tunable is described by a `ParamSpec`;
the ROS layer builds its parameter descriptors and its set-parameters validation from
the same entries (ros/infra/params_decl.py), and `BalanceLoop.set_params` validates
with them, so a range is written once. `validate` raises ValueError naming the
parameter, the value and the allowed range.

The type is the default's: bool, int, float, str, or a list of floats (each item in
the range) or of strings. Ranges are inclusive, as rcl's FloatingPointRange / IntegerRange are.
"""

import dataclasses
import math


def _format_number(value):
    return f'{value:g}' if isinstance(value, float) else str(value)


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """
    One parameter: name, default (its type is the parameter's), and rules.

    `low`/`high` bound numbers (inclusive; for a list, every item), `choices` lists
    the allowed strings, `check` is an optional callable(value) that raises
    ValueError with a reason, `read_only` parameters can only be set at start-up,
    `min_items` is the shortest list allowed.
    """

    name: str
    default: object
    description: str
    unit: str = ''
    low: float = None
    high: float = None
    choices: tuple = None
    read_only: bool = False
    check: object = None
    min_items: int = 1

    @property
    def type_name(self):
        """Return the parameter type: bool, int, float, str, float_list or str_list."""
        if isinstance(self.default, (list, tuple)):
            return 'str_list' if self.default and isinstance(self.default[0], str) \
                else 'float_list'
        return type(self.default).__name__

    def range_text(self):
        """Return the allowed values as text: '[low, high] unit', the choices, or ''."""
        if self.choices is not None:
            return 'one of ' + ', '.join(self.choices)
        if self.low is None and self.high is None:
            return ''
        low = '-inf' if self.low is None else _format_number(self.low)
        high = 'inf' if self.high is None else _format_number(self.high)
        text = f'[{low}, {high}]'
        return f'{text} {self.unit}' if self.unit else text

    def _refuse(self, value, why, label=''):
        allowed = self.range_text()
        suffix = f' (allowed: {allowed})' if allowed else ''
        return ValueError(f'parameter {self.name!r}: {label}{value!r} {why}{suffix}')

    def _number(self, value, label=''):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self._refuse(value, f'is not a number ({type(value).__name__})', label)
        if isinstance(value, float) and not math.isfinite(value):
            raise self._refuse(value, 'is not finite', label)
        if self.low is not None and value < self.low:
            raise self._refuse(value, f'is below the minimum {_format_number(self.low)}', label)
        if self.high is not None and value > self.high:
            raise self._refuse(value, f'is above the maximum {_format_number(self.high)}',
                               label)
        return value

    def validate(self, value):
        """Return `value` if it obeys this spec, else raise ValueError naming why."""
        expected = type(self.default)
        if expected in (list, tuple):
            strings = self.type_name == 'str_list'
            what = 'strings' if strings else 'numbers'
            if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__'):
                raise self._refuse(value, f'is not a list of {what}')
            items = list(value)
            if len(items) < self.min_items:
                raise self._refuse(items, f'has fewer than {self.min_items} items')
            if strings:
                if not all(isinstance(item, str) for item in items):
                    raise self._refuse(items, 'is not a list of strings')
                value = items
            else:
                value = [float(self._number(float(item) if type(item) is int else item,
                                            f'item {k} = '))
                         for k, item in enumerate(items)]
        else:
            if expected is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if not isinstance(value, expected) or (
                    expected is not bool and isinstance(value, bool)):
                raise self._refuse(value, f'is not of type {expected.__name__} '
                                          f'(got {type(value).__name__})')
            if expected in (int, float):
                self._number(value)
            if self.choices is not None and value not in self.choices:
                raise ValueError(f'parameter {self.name!r}: {value!r} is not one of '
                                 f'{", ".join(self.choices)}')
        if self.check is not None:
            try:
                self.check(value)
            except ValueError as exc:
                raise ValueError(f'parameter {self.name!r}: {exc}') from None
        return value

    def help_text(self):
        """Return the description with the unit and the allowed values, for users."""
        text = self.description
        if self.unit:
            text = f'{text} [{self.unit}]'
        allowed = self.range_text()
        if allowed:
            text = f'{text} (allowed: {allowed})'
        return text


def spec_table(specs):
    """Return {name: spec}; raise ValueError on a name listed twice."""
    table = {}
    for spec in specs:
        if spec.name in table:
            raise ValueError(f'parameter {spec.name!r} is listed twice')
        table[spec.name] = spec
    return table
