"""A documented, bounded configuration field (see ``safex_cli.config``)."""

from __future__ import annotations

import dataclasses
from typing import Any


def setting(default: Any, help: str, **bounds: Any) -> Any:
    """A dataclass field with its help text; ``bounds``: ``min``/``max`` (inclusive),
    ``gt``/``lt`` (exclusive), ``choices``, checked wherever the value comes from."""
    return dataclasses.field(default=default, metadata={"help": help, **bounds})
