"""Small wording helpers for what the commands print: a count with its noun in the
right number, and a duration without false precision."""
from __future__ import annotations


def plural(n: int, noun: str, many: str | None = None) -> str:
    """'1 frame', '2 frames', '0 frames'; ``many``: the plural where it is not
    ``noun`` + 's' ('1 metrics row' / '3 metrics rows' need none; 'breath' neither)."""
    n = int(n)
    return f"{n} {noun if n == 1 else (many or noun + 's')}"


def figure(value: float, fmt: str) -> str:
    """``format(value, fmt)``, or 'n/a' for a NaN, a figure the run has no value for
    (the diaphragm's share of a breath without tidal volume), not 'nan%'."""
    return "n/a" if value != value else format(value, fmt)


def seconds(s: float) -> str:
    """A duration in seconds as text, three significant figures below 100 s (0.025,
    1.5, 12.3) and whole seconds above: ``:.2f`` printed 0.025 s as 0.03."""
    s = float(s)
    return f"{s:.3g}" if abs(s) < 100 else f"{s:.0f}"
