"""The input-error types every room of the benchmark raises.

Bad *input* (a malformed scenario file, an unknown option value, a gains file
naming an unknown gain) is an error raised before anything runs, with a
one-line message naming where it was found (file or option), the field, the
value found and what was expected. ``bench`` prints it as ``bench: error:
...`` and exits with status 2; the Python API raises it as is. A run that
diverges or whose law becomes singular is not an error but a *result* (see
:mod:`bench.sim.harness`).

Every type subclasses :class:`InputError` (a :class:`ValueError`), so ``except
InputError`` catches every kind of bad input: :class:`ScenarioError` (a data
file), :class:`bench.registry.UnknownNameError` (an unknown registered name,
also a :class:`LookupError`) and :class:`bench.registry.PluginLoadError` (a
plugin the command needs failed to load, also an :class:`ImportError`).
"""

from __future__ import annotations

from typing import Any

__all__ = ["FieldProblem", "InputError", "ScenarioError", "counted", "input_errors"]


class InputError(ValueError):
    """Bad command-line or API input (exit status 2)."""


class ScenarioError(InputError):
    """Bad scenario input: one line naming file, field, value and expectation."""


class FieldProblem(ScenarioError):
    """Raised by a dataclass's own checks; the TOML reader adds the file and the table prefix."""

    def __init__(self, name: str, value: Any, expected: str):
        self.name, self.value, self.expected = name, value, expected
        super().__init__(f"field '{name}': found {value!r}, expected {expected}")


def counted(n: int, noun: str) -> str:
    """A count with its noun in the number the count needs, for messages and pages: ``1 run``, ``2 runs``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def input_errors() -> tuple[type[BaseException], ...]:
    """Every exception type that means bad input (the CLI's exit status 2)."""
    return (InputError,)


def one_line_warnings() -> None:
    """Show a library warning (numba's fall-back to the numpy engine) as one line, ``bench: warning: ...``, not
    in Python's format (file, line number, category and the source line): in the command's process and in
    every worker process of a sweep (their initializer)."""
    import sys
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"bench: warning: {message}", file=file or sys.stderr)

    warnings.showwarning = show
