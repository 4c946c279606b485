"""Which class a run builds for a learner: its plain module, or the backend beneath it.

Every learner's plain module (autograd and ``torch.optim``, written to be read beside its
reference: ``impl=reference``) is the root. Where a hand-written backend exists (``impl=auto``,
the default), it subclasses the plain module, computes the same step faster on the CPU and keeps
the plain module's checkpoint layout; the plain class names it in ``BACKEND``
(``"package.module:Class"``), imported only when a run picks it, so that a plain file never
imports its backend. This is the one place a backend is chosen.
"""

from __future__ import annotations

import importlib
from typing import ClassVar, Protocol, TypeVar, runtime_checkable

T = TypeVar("T", bound=type)


@runtime_checkable
class Learner(Protocol):
    """What every learner is, SAC, each reward module and the safety model's learner alike,
    plain or backend: a class that names its backend (``BACKEND``, None for a backend or a
    learner without one) and a state that a checkpoint holds and gives back, in one layout for
    the plain module and its backend. How it learns is its own interface: ``SAC.update(batch,
    reward)``, a reward module's ``update(batch)`` and ``reward(batch)`` (``agents/base.py``),
    the safety learner's ``step``."""

    BACKEND: ClassVar[str | None]

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


def pick(plain: T, impl: str) -> T:
    """The class a run with ``impl`` builds for the learner whose plain module is ``plain``: the
    plain module itself with ``impl=reference`` or when it has no backend, else its backend."""
    where = getattr(plain, "BACKEND", None)
    if impl == "reference" or where is None:
        return plain
    module, _, name = where.partition(":")
    backend = getattr(importlib.import_module(module), name)
    assert issubclass(backend, plain), f"{where} does not subclass {plain.__name__}"
    return backend
