"""The declared parameters of the procedural families: each one stated once, everything else derived from it.

A family declares each of its parameters as a `Param`: its default, the values the family accepts (`Number`,
`Integer` or `Choice`: what the argument check enforces), the values `sample_params` draws from (`Uniform`,
`IntRange` or `OneOf`; `None` keeps the default) and a one-line description. A `FamilyParams` holds one family's
parameters in signature order and derives from them the family function's signature (`signature_parameters`), the
*Args* lines of its docstring (`docs`), its argument checks (`check`) and its random parameters (`sample`).

Sampling is exactly reproducible: each sampler makes the same draws from the `torch.Generator`, in the same order,
for the same seed (a `OneOf` draws the samplers among its options first, in order, then picks one option).
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import textwrap
from collections.abc import Iterable, Mapping
from typing import Any

import torch

from ..utils.validation import check_int, check_number

__all__ = [
    "UNIT",
    "Choice",
    "FamilyParams",
    "IntRange",
    "Integer",
    "Number",
    "OneOf",
    "Param",
    "Uniform",
]

# ------------------------------------------------------------------------------------------------- valid values


@dataclasses.dataclass(frozen=True)
class Number:
    """A real number in `[low, high]`; integers are accepted and passed on as `float`."""

    low: float
    high: float

    annotation = "float"

    def describe(self) -> str:
        return f"a number in [{self.low}, {self.high}]"

    def check(self, name: str, value: object) -> float:
        """`value` as a `float`, or a `ValueError` naming `name` and the valid range."""
        return check_number(name, value, self.low, self.high, expected=self.describe())


@dataclasses.dataclass(frozen=True)
class Integer:
    """An integer in `[low, high]`, or the value `off` (which turns the feature off, e.g. 0 rivets) if given."""

    low: int
    high: int
    off: int | None = None

    annotation = "int"

    def describe(self) -> str:
        span = f"an integer in [{self.low}, {self.high}]"
        return span if self.off is None else f"{self.off} or {span}"

    def check(self, name: str, value: object) -> int:
        """`value` itself, or a `ValueError` naming `name` and the valid values."""
        if self.off is not None and isinstance(value, int) and not isinstance(value, bool) and value == self.off:
            return value
        return check_int(name, value, self.low, self.high, expected=self.describe())


@dataclasses.dataclass(frozen=True)
class Choice:
    """One of the names `choices` (a palette's keys, say), or also `None` if `optional`."""

    choices: tuple[str, ...]
    optional: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "choices", tuple(self.choices))

    @property
    def annotation(self) -> str:
        return "str | None" if self.optional else "str"

    def describe(self) -> str:
        return f"{'None or ' if self.optional else ''}one of {self.choices}"

    def check(self, name: str, value: object) -> str | None:
        """`value` itself, or a `ValueError` naming `name` and the valid names."""
        if value is None and self.optional:
            return None
        if not isinstance(value, str) or value not in self.choices:
            raise ValueError(f"`{name}` must be {self.describe()}, got {value!r}.")
        return value


Valid = Number | Integer | Choice

UNIT = Number(0.0, 1.0)
"""The valid values of an amount, a fraction or a probability."""

# ------------------------------------------------------------------------------------------------------ sampling


@dataclasses.dataclass(frozen=True)
class Uniform:
    """A number drawn uniformly from `[low, high]` (one `torch.rand`), rounded to `digits` decimals."""

    low: float
    high: float
    digits: int = 2

    def describe(self) -> str:
        return f"uniform in [{self.low}, {self.high}]"

    def draw(self, generator: torch.Generator) -> float:
        return round(self.low + (self.high - self.low) * float(torch.rand((), generator=generator)), self.digits)

    def values(self) -> tuple[Any, ...]:
        """The extreme values it can draw (to check them against the valid values)."""
        return (round(self.low, self.digits), round(self.high, self.digits))


@dataclasses.dataclass(frozen=True)
class IntRange:
    """An integer drawn uniformly from `[low, high]`, both included (one `torch.randint`)."""

    low: int
    high: int

    def describe(self) -> str:
        return f"an integer in [{self.low}, {self.high}]"

    def draw(self, generator: torch.Generator) -> int:
        return int(torch.randint(self.low, self.high + 1, (1,), generator=generator))

    def values(self) -> tuple[Any, ...]:
        """The extreme values it can draw."""
        return (self.low, self.high)


@dataclasses.dataclass(frozen=True)
class OneOf:
    """One of `options`, each equally likely (repeat an option to make it likelier); an option may itself be a
    sampler, drawn before the pick (`OneOf((0.0, Uniform(0.2, 0.6)))`: zero half the time)."""

    options: tuple[Any, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "options", tuple(self.options))

    def describe(self) -> str:
        inner = ", ".join(o.describe() if isinstance(o, Sampler) else repr(o) for o in self.options)
        return f"one of ({inner})"

    def draw(self, generator: torch.Generator) -> Any:
        options = [o.draw(generator) if isinstance(o, Sampler) else o for o in self.options]
        return options[int(torch.randint(len(options), (1,), generator=generator))]

    def values(self) -> tuple[Any, ...]:
        """Every option, and the extreme values of the samplers among them."""
        return tuple(v for o in self.options for v in (o.values() if isinstance(o, Sampler) else (o,)))


Sampler = Uniform | IntRange | OneOf

# ----------------------------------------------------------------------------------------------------- parameters


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter of a family, declared once.

    Args:
        name: The keyword argument.
        default: Its value when not given (must be valid).
        valid: The values the family accepts (`Number`, `Integer` or `Choice`).
        description: What it does, for the docstring: one line without a final full stop (the valid values, the
            default and what `sample_params` draws follow in parentheses).
        sample: What `sample_params` draws (`Uniform`, `IntRange` or `OneOf`; every value it can draw must be
            valid), or `None` to leave the default.
    """

    name: str
    default: Any
    valid: Valid
    description: str
    sample: Sampler | None = None

    def __post_init__(self) -> None:
        # A declaration that contradicts itself fails at import, not on some seed.
        self.valid.check(self.name, self.default)
        for value in self.sample.values() if self.sample is not None else ():
            self.valid.check(self.name, value)

    def doc(self) -> str:
        """The parameter's *Args* line: description, valid values, default and what `sample_params` draws."""
        drawn = ""
        if self.sample is not None:
            if (
                isinstance(self.sample, OneOf)
                and isinstance(self.valid, Choice)
                and self.sample.options == self.valid.choices
            ):
                drawn = "; sampled: any of them"
            else:
                drawn = f"; sampled: {self.sample.describe()}"
        return f"{self.name}: {self.description} ({self.valid.describe()}; default {self.default!r}{drawn})."


@dataclasses.dataclass(frozen=True)
class FamilyParams:
    """The declared parameters of one family, in signature order.

    Args:
        params: The parameters, in the order of the family function's signature (and of its checks).
        sample_order: The order in which `sample` draws the sampled parameters, when it is not `params`' order.
    """

    params: tuple[Param, ...]
    sample_order: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        names = [param.name for param in self.params]
        if len(set(names)) != len(names):
            raise ValueError(f"`params` must have distinct names, got {names}.")
        sampled = [param.name for param in self.params if param.sample is not None]
        if self.sample_order is not None and sorted(self.sample_order) != sorted(sampled):
            raise ValueError(f"`sample_order` must order the sampled parameters {sampled}, got {self.sample_order}.")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(param.name for param in self.params)

    def defaults(self) -> dict[str, Any]:
        """Every parameter's default, in signature order."""
        return {param.name: param.default for param in self.params}

    def check(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """Checks a value for every parameter, in signature order, and returns them as the family uses them (numbers
        as `float`); a `ValueError` names the first invalid parameter and its valid values."""
        return {param.name: param.valid.check(param.name, values[param.name]) for param in self.params}

    def sample(self, generator: torch.Generator) -> dict[str, Any]:
        """Random values of the sampled parameters (the others keep their defaults), in signature order."""
        by_name = {param.name: param for param in self.params}
        order = self.sample_order or [param.name for param in self.params if param.sample is not None]
        drawn = {name: by_name[name].sample.draw(generator) for name in order}
        return {name: drawn[name] for name in self.names if name in drawn}

    def signature_parameters(self) -> list[inspect.Parameter]:
        """The parameters as `inspect.Parameter`s (positional or keyword, with their defaults and types)."""
        return [
            inspect.Parameter(
                param.name,
                inspect.Parameter.POSITIONAL_OR_KEYWORD,
                default=param.default,
                annotation=param.valid.annotation,
            )
            for param in self.params
        ]

    def docs(self, indent: str = "    ", width: int = 115) -> Iterable[str]:
        """The *Args* lines of every parameter, wrapped to `width` (115: 119 columns once the docstring sits in a
        function body) with continuation lines indented once more."""
        for param in self.params:
            # No line break inside a numeric range such as "[0.1, 0.9]".
            text = re.sub(r"(\[[-+.\w]+), ", "\\1\0", param.doc())
            lines = textwrap.fill(text, width=width, initial_indent=indent, subsequent_indent=indent * 2)
            yield lines.replace("\0", ", ")
