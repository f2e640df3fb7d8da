"""Where a YAML text is broken, in the words an editor jumps to: ``line 3, column 7: ...``.

PyYAML's (and so OmegaConf's) messages name ``"<unicode string>"`` instead of the file, over
several lines; configs, import maps and ``--set`` values all report their syntax errors through
:func:`yaml_problem`, prefixed with the file they read.
"""

from __future__ import annotations

__all__ = ["yaml_problem"]


def yaml_problem(exc: BaseException, *, position: bool = True) -> str:
    """``line L, column C: <what is wrong>`` (1-based, as editors count) for a YAML syntax
    error (without the position when not ``position``); the first line of the message for any
    other error."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None)
    context = getattr(exc, "context", None)
    words = " ".join(str(w) for w in (problem, context and f"({context})") if w)
    if not words:
        words = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    if mark is None or not position:
        return words
    return f"line {mark.line + 1}, column {mark.column + 1}: {words}"
