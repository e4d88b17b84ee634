"""What each numeric setting may hold (`Rule`), checked with one message format for every config.

A config lists a `Rule` per numeric field and checks them where it is made (``__post_init__``, or
`winjax.ppo.hparams.HParams.create` and ``replace``), so a bad value is refused with a line that names
the field, says what is allowed and shows what was found::

    PPOConfig.num_envs must be an integer >= 1, got -4

instead of failing later, deep inside a compiled program. Imports no JAX.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping

import numpy as np

I32_MAX = 2**31 - 1  # the largest count an int32 setting (or a counter compared with it) holds


@dataclasses.dataclass(frozen=True)
class Rule:
    """What one numeric setting may hold.

    Attributes:
        integer: an integer (else a real number, integers included). Booleans are never numbers here.
        low, high: the bounds, inclusive unless ``low_open`` / ``high_open``.
        low_open, high_open: the bound itself is excluded.
        optional: None is allowed too.
        infinite: +inf is allowed (otherwise every number must be finite; NaN never is).
        shape: ``()`` one number; ``(n,)`` a tuple of n numbers; ``(None,)`` a tuple of any length;
            ``(None, 3)`` a tuple of triples. Every number obeys the bounds.
        note: what a special value means, said after the range, e.g. ``"0: all CPUs"``.
    """

    integer: bool = False
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    optional: bool = False
    infinite: bool = False
    shape: tuple[int | None, ...] = ()
    note: str = ""

    def accepts(self, value) -> bool:
        """Whether ``value`` is one number this rule allows (shape and None aside)."""
        if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, numbers.Integral if self.integer else numbers.Real
        ):
            return False
        if not self.integer:
            value = float(value)
            if math.isnan(value) or (math.isinf(value) and not (self.infinite and value > 0)):
                return False
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def allowed(self, shape: tuple[int | None, ...] | None = None) -> str:
        """What the rule allows, in words: ``"an integer >= 1"``, ``"a tuple of 3 finite numbers > 0"``."""
        shape = self.shape if shape is None else shape
        text = self._nouns(shape, plural=False) + self._range()
        if self.infinite and not self.note:
            text += " (inf allowed)"
        if self.note:
            text += f" ({self.note})"
        return f"None or {text}" if self.optional and shape == self.shape else text

    def _nouns(self, shape, plural: bool) -> str:
        if shape:
            count = "" if shape[0] is None else f"{shape[0]} "
            return ("tuples" if plural else "a tuple") + f" of {count}" + self._nouns(shape[1:], True)
        if self.integer:
            return "integers" if plural else "an integer"
        kind = "number" if self.infinite else "finite number"
        return f"{kind}s" if plural else f"a {kind}"

    def _range(self) -> str:
        low, high = math.isfinite(self.low), math.isfinite(self.high)
        if low and high:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            return f" in {left}{_fmt(self.low)}, {_fmt(self.high)}{right}"
        if low:
            return f" {'>' if self.low_open else '>='} {_fmt(self.low)}"
        if high:
            return f" {'<' if self.high_open else '<='} {_fmt(self.high)}"
        return ""


def _fmt(x: float) -> str:
    if float(x).is_integer() and abs(x) < 1e15:
        return str(int(x))
    return f"{x:.6g}"


def check(where: str, value, rule: Rule) -> None:
    """Raises ``ValueError("{where} must be {allowed}, got {value!r}")`` unless ``rule`` allows ``value``.

    For tuples, the message names the first bad element (``SceneConfig.window_size[1]``).
    """
    if value is None and rule.optional:
        return
    _check(where, value, rule, rule.shape)


def _check(where: str, value, rule: Rule, shape: tuple[int | None, ...]) -> None:
    if not shape:
        if not rule.accepts(value):
            raise ValueError(f"{where} must be {rule.allowed(())}, got {value!r}")
        return
    if not isinstance(value, (tuple, list)) or (shape[0] is not None and len(value) != shape[0]):
        raise ValueError(f"{where} must be {rule.allowed(shape)}, got {value!r}")
    for i, item in enumerate(value):
        _check(f"{where}[{i}]", item, rule, shape[1:])


def check_fields(obj, rules: Mapping[str, Rule]) -> None:
    """`check` of every field of ``obj`` that ``rules`` names (messages say ``Type.field``)."""
    owner = type(obj).__name__
    for name, rule in rules.items():
        check(f"{owner}.{name}", getattr(obj, name), rule)


def check_elements(where: str, array, rule: Rule) -> None:
    """`check` of every element of a concrete array of any shape (settings stacked per seed)."""
    a = np.asarray(array)
    if rule.integer and a.dtype.kind not in "iu":
        raise ValueError(f"{where} must be {rule.allowed(())}, got an array of {a.dtype}")
    if not rule.integer and a.dtype.kind not in "iuf":
        raise ValueError(f"{where} must be {rule.allowed(())}, got an array of {a.dtype}")
    for index in np.ndindex(a.shape):
        item = a[index]
        if not rule.accepts(item.item()):
            at = "" if a.ndim == 0 else "[" + ", ".join(map(str, index)) + "]"
            raise ValueError(f"{where}{at} must be {rule.allowed(())}, got {item!s}")


# Rules many fields share.
POSITIVE = Rule(low=0.0, low_open=True)
NONNEGATIVE = Rule(low=0.0)
FINITE = Rule()
FRACTION = Rule(low=0.0, high=1.0)
COUNT = Rule(integer=True, low=1)  # one or more
SIZE = Rule(integer=True, low=0)  # zero or more
I32_SIZE = Rule(integer=True, low=0, high=I32_MAX)  # zero or more, held by an int32


def hparam(default: float, rule: Rule, doc: str):
    """A field of `winjax.ppo.hparams.HParams` or of a strategy's group of it: its default, rule and
    meaning, declared once (a `dataclasses.field` with them as metadata)."""
    return dataclasses.field(metadata={"default": default, "rule": rule, "doc": doc})
