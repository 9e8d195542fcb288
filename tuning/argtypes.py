"""argparse ``type=`` validators shared by every command line of the project.

A bad option must be refused the argparse way — ``prog: error: argument
--lr: must be a finite number > 0, got 'nan'`` on stderr, exit status 2 —
before anything is compiled or written. Each factory below returns a
callable for ``add_argument(type=...)`` that converts the string and raises
``argparse.ArgumentTypeError`` with the allowed range; argparse adds the
option's name. ``type=`` also applies to string defaults, so a default is
checked the same way.

Files a user names (checkpoints, chunk files, gains files, configs) are
checked where they are read: :class:`InputFileError` carries the file name
and the problem; :class:`UsageError` is a combination of options found bad
after parsing. :func:`run_main` (the ``__main__`` of a CLI) and :func:`guard`
turn both into one ``prog: error: ...`` line, exit status 2, no traceback.

Pure argparse/stdlib helpers: no JAX import, so ``--help`` and a refused
command line stay instant.
"""
from __future__ import annotations

import argparse
import json
import math
import os
from typing import Any, Callable, Iterable, Optional, Sequence

__all__ = [
    "InputFileError", "UsageError", "guard", "run_main", "load_json",
    "positive_int", "non_negative_int", "int_in",
    "finite_float", "finite_positive_float", "non_negative_float", "float_in", "fraction_in",
    "float_list", "int_list", "float_range", "name_list", "checked", "check_horizon",
    "existing_file", "existing_dir", "existing_path", "output_dir",
]


def _fail(what: str, text: str):
    raise argparse.ArgumentTypeError(f"{what}, got {text!r}")


def _to_float(text: str, what: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        _fail(what, text)
    if not math.isfinite(value):
        _fail(what, text)
    return value


def _to_int(text: str, what: str) -> int:
    try:
        return int(text)
    except (TypeError, ValueError):
        _fail(what, text)


def _named(fn: Callable, name: str) -> Callable:
    # argparse prints ``invalid <__name__> value`` when a type raises ValueError; ours raise
    # ArgumentTypeError (message printed as is), the name only shows in --help/debugging.
    fn.__name__ = name
    return fn


def int_in(lo: Optional[int] = None, hi: Optional[int] = None) -> Callable[[str], int]:
    """An integer in ``[lo, hi]`` (either end None: unbounded)."""
    if lo is not None and hi is not None:
        what = f"must be an integer in [{lo}, {hi}]"
    elif lo is not None:
        what = f"must be an integer >= {lo}"
    elif hi is not None:
        what = f"must be an integer <= {hi}"
    else:
        what = "must be an integer"

    def parse(text: str) -> int:
        value = _to_int(text, what)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            _fail(what, text)
        return value

    return _named(parse, "int")


positive_int = int_in(1)
positive_int.__doc__ = "An integer >= 1 (iterations, samples, batch sizes)."
non_negative_int = int_in(0)
non_negative_int.__doc__ = "An integer >= 0 (seeds, counts that may be zero)."


def float_in(lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False,
             hi_open: bool = False, unit: str = "") -> Callable[[str], float]:
    """A finite float in the interval from lo to hi (open or closed ends); ``unit`` for the message."""
    u = f" {unit}" if unit else ""
    if math.isinf(lo) and math.isinf(hi):
        what = f"must be a finite number{u}"
    elif math.isinf(hi):
        what = f"must be a finite number {'>' if lo_open else '>='} {lo:g}{u}"
    elif math.isinf(lo):
        what = f"must be a finite number {'<' if hi_open else '<='} {hi:g}{u}"
    else:
        what = f"must be a finite number in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{u}"

    def parse(text: str) -> float:
        value = _to_float(text, what)
        if value < lo or value > hi or (lo_open and value == lo) or (hi_open and value == hi):
            _fail(what, text)
        return value

    return _named(parse, "float")


finite_float = float_in()
finite_float.__doc__ = "Any finite float (no nan/inf)."
finite_positive_float = float_in(0.0, lo_open=True)
finite_positive_float.__doc__ = "A finite float > 0 (step sizes, horizons, learning rates)."
non_negative_float = float_in(0.0)
non_negative_float.__doc__ = "A finite float >= 0 (noise levels; smoothing widths where 0 means exact)."


def fraction_in(lo: float = 0.0, hi: float = 1.0, lo_open: bool = False, hi_open: bool = False) -> Callable[[str], float]:
    """A finite float in ``[lo, hi]`` by default; e.g. ``fraction_in(0, 1, hi_open=True)`` for a mismatch
    ``m`` of ``U(1 ± m)`` that must keep masses positive."""
    return float_in(lo, hi, lo_open, hi_open)


def _list_of(each: Callable[[str], Any], what: str, n: Optional[int], sep: str) -> Callable[[str], tuple]:
    """Parser of a ``sep``-separated list (exactly ``n`` entries if given), each parsed by ``each``."""
    count = f"{n} " if n else ""

    def parse(text: str) -> tuple:
        parts = [p.strip() for p in str(text).split(sep) if p.strip()]
        if not parts or (n is not None and len(parts) != n):
            _fail(f"must be {count}comma-separated {what}", text)
        out = []
        for p in parts:
            try:
                out.append(each(p))
            except argparse.ArgumentTypeError as err:
                raise argparse.ArgumentTypeError(f"entry {p!r} of {text!r}: {err}") from None
        return tuple(out)

    return parse


def float_list(n: Optional[int] = None, each: Optional[Callable[[str], float]] = None,
               sep: str = ",") -> Callable[[str], tuple]:
    """A comma-separated list of floats (exactly ``n`` if given), each checked by ``each``."""
    return _named(_list_of(each or finite_float, "numbers", n, sep), "float list")


def int_list(each: Optional[Callable[[str], int]] = None, sep: str = ",") -> Callable[[str], tuple]:
    """A comma-separated list of integers, each checked by ``each`` (default: >= 1)."""
    return _named(_list_of(each or positive_int, "integers", None, sep), "int list")


def float_range(lo: float = -math.inf, hi: float = math.inf, unit: str = "") -> Callable[[str], tuple]:
    """``"a,b"`` with ``lo <= a <= b <= hi``: the bounds of a uniform distribution."""
    each = float_in(lo, hi, unit=unit)

    def parse(text: str) -> tuple:
        a, b = float_list(2, each)(text)
        if a > b:
            _fail("must be 'low,high' with low <= high", text)
        return a, b

    return _named(parse, "range")


def name_list(allowed: Iterable[str], allow_empty: bool = True, sep: str = ",") -> Callable[[str], tuple]:
    """A comma-separated list of names, each one of ``allowed``."""
    allowed = tuple(allowed)

    def parse(text: str) -> tuple:
        parts = tuple(p.strip() for p in str(text).split(sep) if p.strip())
        if not parts and not allow_empty:
            _fail(f"must name at least one of {list(allowed)}", text)
        bad = [p for p in parts if p not in allowed]
        if bad:
            raise argparse.ArgumentTypeError(f"unknown name(s) {bad} in {text!r}; allowed: {list(allowed)}")
        return parts

    return _named(parse, "names")


def checked(parse: Callable[[str], object]) -> Callable[[str], str]:
    """Validate with ``parse`` but hand the text on unchanged (for options the program splits itself)."""

    def keep(text: str) -> str:
        parse(text)
        return text

    return _named(keep, getattr(parse, "__name__", "value"))


def check_horizon(parser: argparse.ArgumentParser, horizon: Optional[float], dt: Optional[float],
                  what: str = "--horizon/--dt") -> None:
    """``parser.error`` unless the horizon is at least one control period and a whole number of them
    (None: the scenario's value, not checked here)."""
    if horizon is None or dt is None:
        return
    ratio = horizon / dt
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio):
        parser.error(f"argument {what}: the horizon {horizon:g} s must be a whole number (>= 1) of control "
                     f"periods dt = {dt:g} s")


def existing_file(text: str) -> str:
    """A path to an existing regular file."""
    if not os.path.exists(text):
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    if not os.path.isfile(text):
        raise argparse.ArgumentTypeError(f"{text}: not a regular file")
    return text


def existing_path(text: str) -> str:
    """A path to an existing file or folder."""
    if not os.path.exists(text):
        raise argparse.ArgumentTypeError(f"{text}: no such file or folder")
    return text


def existing_dir(text: str) -> str:
    """A path to an existing folder."""
    if not os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text}: no such folder")
    return text


def output_dir(text: str) -> str:
    """An output folder: may not exist yet, but must not be an existing file."""
    if os.path.exists(text) and not os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text}: exists and is not a folder")
    return text


class InputFileError(ValueError):
    """A file the user named is missing, unreadable, corrupt or of the wrong kind.

    ``str(err)`` is one line, ``"<path>: <problem>"``.
    """

    def __init__(self, path, problem: str):
        self.path, self.problem = str(path), problem
        super().__init__(f"{self.path}: {problem}")


def load_json(path, what: str = "JSON file", required: Sequence[str] = ()) -> dict:
    """Read a JSON object from ``path``; :class:`InputFileError` naming the file if it is missing,
    unreadable, not valid JSON, not an object, or lacks one of the ``required`` keys."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise InputFileError(path, f"{what} not found") from None
    except IsADirectoryError:
        raise InputFileError(path, f"{what} expected, found a folder") from None
    except OSError as err:
        raise InputFileError(path, f"cannot read {what}: {err.strerror or err}") from None
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputFileError(path, f"corrupt {what} (not valid JSON: {err})") from None
    if not isinstance(data, dict):
        raise InputFileError(path, f"{what} must hold a JSON object, found {type(data).__name__}")
    missing = [k for k in required if k not in data]
    if missing:
        raise InputFileError(path, f"not a {what}: missing key(s) {missing}")
    return data


def host_devices(text: str) -> str:
    """``--host-devices``: 'auto', 'none' or an integer >= 1 (see :func:`jaxrobot.montecarlo.force_host_devices`)."""
    if text in ("auto", "none"):
        return text
    positive_int(text)
    return text


class UsageError(ValueError):
    """A command line that parsed but makes no sense as a whole (checked after parsing, before any
    compilation or write): e.g. a horizon that is not a whole number of control periods."""


def guard(parser: argparse.ArgumentParser, fn: Callable, *args, catch=(InputFileError,), **kwargs):
    """Call ``fn(*args, **kwargs)``; a user's mistake (``catch``, default :class:`InputFileError`)
    becomes ``parser.error`` — one ``prog: error: ...`` line and exit status 2, no traceback."""
    try:
        return fn(*args, **kwargs)
    except catch as err:
        parser.error(str(err))


def run_main(main: Callable, build_parser: Callable[[], argparse.ArgumentParser], argv=None) -> int:
    """Entry point of a ``python -m`` CLI: ``main(argv)``, with a user's mistake found after parsing
    (:class:`InputFileError`, :class:`UsageError`) reported as ``prog: error: ...``, exit status 2."""
    result = guard(build_parser(), main, argv, catch=(InputFileError, UsageError))
    return 0 if result is None else int(result)
