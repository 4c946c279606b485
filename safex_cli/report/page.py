"""A results page in three parts: (a) its design, typed before its data and, for an experiment that
declared it, frozen by a digest; (b) its results, generated: blocks that ``safex page`` fills from
the files they name (a report's ``results.md``, a table, a comparison); (c) a short reading, typed,
that adds no figure the generated part does not hold.

A block is the text between a line ``<!-- generated from FILE ... -->`` (FILE relative to the
page) and ``<!-- end of the generated block -->``. A declaration is the text between the lines
``<!-- the declaration ... -->`` and ``<!-- end of the declaration -->``; its SHA-256 (less its
amendments, each starting ``Amendment YYYY-MM-DD:``) is committed beside the page in
``declaration.sha256``, so a change of a declaration is seen without reading git history (it
holds in a shallow clone).
"""

from __future__ import annotations

import hashlib
import re
from decimal import Decimal, InvalidOperation
from pathlib import Path

from safex_cli.errors import SafexError
from safex_cli.files import atomic_write

BEGIN = re.compile(r"^<!-- generated from (\S+) .*-->$")
END = "<!-- end of the generated block -->"
DECLARATION_BEGIN = re.compile(r"^<!-- the declaration\b.*-->$")
DECLARATION_END = "<!-- end of the declaration -->"
DIGEST_FILE = "declaration.sha256"
AMENDMENT = re.compile(r"^\s*(?:[-*]\s+)?\**Amendment \d{4}-\d{2}-\d{2}:")


def _blocks(lines: list[str], page: Path) -> list[tuple[int, int, str]]:
    """(begin, end, file) of each generated block, by line index; an unclosed one is refused."""
    out, i = [], 0
    while i < len(lines):
        m = BEGIN.match(lines[i])
        if m:
            j = next((k for k in range(i + 1, len(lines)) if lines[k] == END), None)
            if j is None:
                raise SafexError(f"{page}: the block generated from {m.group(1)} has no end line.")
            out.append((i, j, m.group(1)))
            i = j
        i += 1
    return out


def fill(page: Path) -> list[str]:
    """Fill each generated block of ``page`` from the file it names (written atomically, only
    when every named file is there); returns the files used."""
    lines = page.read_text().splitlines()
    blocks = _blocks(lines, page)
    if not blocks:
        raise SafexError(f"{page} has no generated block (a line '<!-- generated from FILE -->').")
    texts = {}
    for _, _, name in blocks:
        source = page.parent / name
        if not source.is_file():
            raise SafexError(f"{page} fills a block from {source}, which does not exist.")
        texts[name] = source.read_text().rstrip("\n").splitlines()
    out, last = [], 0
    for begin, end, name in blocks:
        out += lines[last : begin + 1] + texts[name]
        last = end
    out += lines[last:]
    atomic_write(page, "\n".join(out) + "\n")
    return [name for _, _, name in blocks]


def generated(page_text: str, page: Path) -> dict[str, str]:
    """Each block's text, by the file it names."""
    lines = page_text.splitlines()
    return {name: "\n".join(lines[b + 1 : e]) for b, e, name in _blocks(lines, page)}


def parts(page_text: str, page: Path) -> tuple[str, str]:
    """(declaration, typed): the text between the declaration's lines (empty where the page
    declares nothing), and the typed rest outside it and every generated block."""
    lines = page_text.splitlines()
    keep = [True] * len(lines)
    declaration = ""
    begin = next((k for k, ln in enumerate(lines) if DECLARATION_BEGIN.match(ln)), None)
    if begin is not None:
        if DECLARATION_END not in lines[begin:]:
            raise SafexError(f"{page}: its declaration has no end line ({DECLARATION_END}).")
        end = lines.index(DECLARATION_END, begin)
        declaration = "\n".join(lines[begin + 1 : end])
        keep[begin : end + 1] = [False] * (end + 1 - begin)
    for b, e, _ in _blocks(lines, page):
        keep[b : e + 1] = [False] * (e + 1 - b)
    return declaration, "\n".join(ln for k, ln in enumerate(lines) if keep[k])


def declaration_digest(declaration: str) -> str:
    """The SHA-256 of a declaration less its dated amendments: a line that starts one, and the
    lines that go on with it (up to a blank line, a list item, a heading or a table row)."""
    kept, amending = [], False
    for line in declaration.splitlines():
        if AMENDMENT.match(line):
            amending = True
            continue
        if amending and line.strip() and not line.lstrip().startswith(("- ", "#", "|", "* ")):
            continue
        amending = False
        if line.strip():  # blank lines aside: an amendment brings its own
            kept.append(line)
    return hashlib.sha256("\n".join(kept).encode()).hexdigest()


# --- figures: every number of a typed part must be one the generated part or declaration holds

_NUMBER = re.compile(
    r"(?<![\w.])[+\-−]?(?:\d{1,3}(?:,\d{3})+|\d+)(?:\.\d+)?(?![\w])"  # 1,101 or 1101.5
)
_SKIP = [
    re.compile(r"`[^`]*`"),  # code: commands and settings, not figures
    re.compile(r"\]\([^)]*\)"),  # a link's target
    re.compile(r"\b\d{4}-\d{2}-\d{2}(?:T[\d:]+Z)?\b"),  # a date
    re.compile(r"\b\d{1,2}:\d{2}(?::\d{2})?\b"),  # a time of day
    re.compile(r"<!--.*?-->"),  # a marker
]


def _value(token: str) -> Decimal | None:
    try:
        return Decimal(token.replace(",", "").replace("−", "-").lstrip("+"))
    except InvalidOperation:
        return None


def numbers(text: str) -> list[str]:
    """The figures of a text: numbers outside code, link targets, dates and times of day."""
    for skip in _SKIP:
        text = skip.sub(" ", text)
    return [m.group(0) for m in _NUMBER.finditer(text)]


def unbacked(typed: str, sources: list[str]) -> list[str]:
    """The figures of ``typed`` that no number of ``sources`` gives at their printed precision
    (0.81 is backed by 0.8147, not by 0.8047; 1101 by 1101 or 1100.6, not by 1100)."""
    values = [v for s in sources for t in numbers(s) if (v := _value(t)) is not None]
    by_places: dict[int, set[Decimal]] = {}
    missing = []
    for token in dict.fromkeys(numbers(typed)):
        v = _value(token)
        if v is None:
            continue
        places = max(-v.as_tuple().exponent, 0)
        if places not in by_places:
            q = Decimal(1).scaleb(-places)
            by_places[places] = {abs(x).quantize(q) for x in values if abs(x) < Decimal(10) ** 15}
        if abs(v) not in by_places[places]:
            missing.append(token)
    return missing
