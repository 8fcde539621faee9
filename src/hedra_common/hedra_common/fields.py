"""
Checks for the fields of loaded documents; each failure is an :class:`InputError`.

Every check takes the field's dotted path (``actuators.a0.pulley_radius``) so that the
error names it; the loader adds the file with :meth:`InputError.located`.
"""

import difflib
import math

from hedra_common.safe_yaml import InputError


def join(path, key):
    """Return the dotted path of ``key`` under ``path``."""
    return f'{path}.{key}' if path else str(key)


def describe(value, limit=40, quote=True):
    """Return a short ``repr`` of a value for an error message (never kilobytes of it)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10 ** 30:
        bits = abs(value).bit_length()
        if bits > 10_000:  # str() of an int beyond 4300 digits raises
            return f'an integer of about {int(bits * math.log10(2)) + 1} digits'
        return f'an integer of {len(str(abs(value)))} digits'
    text = repr(value) if quote or not isinstance(value, str) else value
    return text if len(text) <= limit else text[:limit] + '...'


def mapping(value, path, what='a mapping'):
    """Return ``value`` when it is a dict, else raise naming the path."""
    if not isinstance(value, dict):
        raise InputError(path or '(top level)', f'expected {what}, got {describe(value)}')
    return value


def check_keys(value, allowed, path=''):
    """
    Refuse keys that are not strings or not in ``allowed`` (with a "did you mean" hint).

    :param value: a dict
    :param allowed: the accepted keys
    :param path: the dict's own path
    """
    allowed = list(allowed)
    for key in value:
        if not isinstance(key, str):
            raise InputError(join(path, describe(key)),
                             f'keys must be names, got {type(key).__name__} {describe(key)}')
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
            hint = f' (did you mean {close[0]!r}?)' if close else \
                f' (known: {", ".join(sorted(allowed))})'
            raise InputError(join(path, describe(key, quote=False)), 'unknown field' + hint)


def number(value, path, low=-math.inf, high=math.inf, integer=False, above=None):
    """
    Return a finite number within ``[low, high]`` (and ``> above`` if given).

    Booleans are not numbers; an integer field takes a float only when it is integral.

    :raises InputError: naming the path and the value
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(path, f'expected a number, got {describe(value)}')
    if integer:
        if isinstance(value, float) and not value.is_integer():
            raise InputError(path, f'expected an integer, got {describe(value)}')
        if isinstance(value, float):
            value = int(value)
    else:
        try:
            value = float(value)
        except OverflowError:
            raise InputError(path, f'must be finite, got {describe(value)}') from None
        if not math.isfinite(value):
            raise InputError(path, f'must be finite, got {describe(value)}')
    if above is not None and not value > above:
        raise InputError(path, f'must be > {above:g}, got {describe(value)}')
    if not low <= value <= high:
        raise InputError(path, f'must be in [{low:g}, {high:g}], got {describe(value)}')
    return value


def choice(value, path, choices):
    """Return ``value`` when it is one of the strings ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise InputError(path, f'must be one of {", ".join(map(str, choices))}, got '
                               f'{describe(value)}')
    return value


def text(value, path, empty=False):
    """Return a string value (non-empty unless ``empty``)."""
    if not isinstance(value, str) or (not empty and not value):
        raise InputError(path, f'expected {"a" if empty else "a non-empty"} string, got '
                               f'{describe(value)}')
    return value


def floats(value, path, size, low=-math.inf, high=math.inf):
    """Return a list of exactly ``size`` finite floats in ``[low, high]``."""
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise InputError(path, f'expected {size} numbers, got {describe(value)}')
    return [number(v, f'{path}[{i}]', low, high) for i, v in enumerate(value)]


def as_list(values):
    """
    Return ``values`` as a list with its items as given, to echo a refused input back.

    ``None`` stays ``None`` and a scalar becomes a one-item list; nothing is converted, so a
    value that is not a number survives for the message or document that names it.
    """
    if values is None:
        return None
    try:
        return list(values)
    except TypeError:
        return [values]
