"""The one exception type a user can cause; the CLI turns it into one sentence and exit 2."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class SafexError(Exception):
    """A problem with the user's input (file, option, environment), stated as one sentence."""


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the choice closest to ``word`` (difflib, case ignored), or
    '' when none is close: the hint that goes after the unknown name in an error."""
    by_lower = {c.lower(): c for c in choices}
    close = difflib.get_close_matches(word.lower(), list(by_lower), n=1, cutoff=0.6)
    return f" (did you mean '{by_lower[close[0]]}'?)" if close else ""


def unknown(what: str, name: str, known) -> SafexError:
    """The error for a name not among ``known``, e.g. "Unknown algorithm 'sack' (did you mean
    'sac'?): use one of sac, proto, l2e."."""
    return SafexError(
        f"Unknown {what} '{name}'{did_you_mean(name, known)}: use one of {', '.join(known)}."
    )


class Interrupted(Exception):
    """The user stopped the work (Ctrl-C, SIGTERM) where nothing of it is kept but what resumes
    it; the CLI prints its one sentence and exits with status 130."""
