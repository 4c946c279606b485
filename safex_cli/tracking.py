"""Weights & Biases, optional (the ``wandb`` extra): one W&B run per safex run.

``--wandb PROJECT`` mirrors what the run writes to its own files: ``config.json`` as the W&B
run's config, the training scalars (``scalars.csv``) and each episode's row (``episodes.csv``)
as its history, at the run's environment step. The W&B run is named after the run directory and
grouped by experiment; its id is kept in the run directory (``wandb-id``), so that ``--resume``
continues the same W&B run.

A resumed run rewinds its W&B run to the checkpoint's step (W&B's ``resume_from``, in beta in
W&B 0.31): what the stopped process sent after its checkpoint is dropped when the runs reach the
server, as the TensorBoard events after a checkpoint are trimmed, and the resumed process sends
those steps again. ``WANDB_MODE=offline`` keeps everything on this machine (``wandb sync``
uploads it).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from safex_cli.errors import SafexError
from safex_cli.files import atomic_write

ID_FILE = "wandb-id"


@dataclass(frozen=True)
class Wandb:
    """Where a run's mirror goes: the W&B project, and the group (the experiment)."""

    project: str
    group: str = "default"


def require_wandb() -> None:
    """Refuse ``--wandb`` in one sentence where the extra is not installed."""
    try:
        import wandb  # noqa: F401
    except ImportError:
        raise SafexError(
            "--wandb needs Weights & Biases: install safex with the 'wandb' extra "
            "(pip install 'safex[wandb]')."
        ) from None


class WandbMirror:
    """The W&B run of one safex run (see the module's text)."""

    def __init__(self, target: Wandb, out: Path, cfg: Any, resume_step: int | None = None):
        """Start the W&B run of a new safex run (nothing is written to ``out`` until
        :meth:`keep_id`), or continue that of a resumed one from ``resume_step``, its
        checkpoint's environment step: W&B rewinds the run's history there (``resume_from``),
        dropping what the stopped process sent after its checkpoint."""
        import wandb

        self.out = out
        id_file = out / ID_FILE
        self.resumed = resume_step is not None and id_file.exists()
        self.id = id_file.read_text().strip() if self.resumed else os.urandom(6).hex()
        where: dict[str, Any] = {"id": self.id}
        if self.resumed:
            where = {"resume_from": f"{self.id}?_step={resume_step}"}
        try:
            self.run = wandb.init(
                project=target.project,
                group=target.group,
                name=str(out),
                config={**asdict(cfg), "run_dir": str(out)},
                settings=wandb.Settings(console="off", silent=True),
                dir=os.environ.get("WANDB_DIR"),
                **where,
            )
        except Exception as e:  # not logged in, no network, a bad project name
            cause = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise SafexError(
                f"Weights & Biases could not start the run of {out}: {cause.rstrip('.')} "
                "(WANDB_MODE=offline keeps it on this machine)."
            ) from None

    def keep_id(self) -> None:
        """Write the W&B run's id into the run directory, for ``--resume``."""
        if not self.resumed:
            atomic_write(self.out / ID_FILE, self.id + "\n")

    def scalars(self, step: int, values: dict[str, float | str]) -> None:
        self.run.log({k: v for k, v in values.items() if v != ""}, step=step)

    def episode(self, step: int, row: dict[str, Any]) -> None:
        values = {f"episodes/{k}": float(v) for k, v in row.items() if k != "phase" and v != ""}
        values["episodes/explore"] = int(row["phase"] == "explore")
        values["charts/episodic_return"] = float(row["return"])
        values["charts/episodic_length"] = row["length"]
        self.run.log(values, step=step)

    def close(self, finished: bool) -> None:
        self.run.finish(exit_code=0 if finished else 130)
