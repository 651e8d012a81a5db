"""Error types. Each subclasses a built-in so callers can catch the usual exceptions.

Messages name the field, the offending value and the valid range.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A parameter set, preset or keyword argument is invalid (names the field)."""


class UnknownKeyError(ConfigError, KeyError):
    """A configuration mapping holds a key the dataclass does not define."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class CycleFileError(ValueError):
    """A drive-cycle file is malformed (names the row and column)."""


class ActionError(ValueError):
    """An action given to an environment is not finite or has the wrong shape."""


class InfeasibleError(ValueError):
    """A requested operating point or design cannot be realised (names the limit)."""


class ConvergenceError(RuntimeError):
    """An iterative procedure (e.g. ECMS equivalence-factor tuning) did not converge."""


class OptionalDependencyError(ImportError):
    """An optional dependency is missing; the message carries the install hint."""


def require(module: str, extra: str):
    """Import ``module`` or raise :class:`OptionalDependencyError` naming the extra."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise OptionalDependencyError(
            f"{module} is required for this feature: pip install 'hevgym[{extra}]'"
        ) from exc


def check_range(name: str, value: float, low: float | None, high: float | None) -> None:
    """Raise :class:`ConfigError` unless ``low <= value <= high`` (None = unbounded).

    ``value`` must be a number: a string (``"1"``) or a bool (``True``), which ``float``
    would turn into one, is refused as not a number.
    """
    import math

    import numpy as np

    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise ConfigError(f"{name}={value!r} is not a number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}={value!r} is not a number") from None
    if math.isnan(v) or (low is not None and v < low) or (high is not None and v > high):
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        raise ConfigError(f"{name}={value!r} is outside the valid range [{lo}, {hi}]")
