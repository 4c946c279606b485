"""The training scalars' names as files hold them, read without torch (the report reads them):
the tags renamed since runs were logged under an older name, read and resumed under the new one.
"""

from __future__ import annotations

from pathlib import Path

RENAMED_TAGS = {"explore/proto_loss": "explore/repr_loss"}  # URLB's Proto logs repr_loss


def read_scalars(path: Path):
    """A run's ``scalars.csv`` as a DataFrame, an older run's renamed tags under their new
    names; a damaged one (empty, not a table, no ``step`` column, a step that is not a finite
    number) is refused in one sentence. An empty cell is a window without that scalar."""
    import numpy as np
    import pandas as pd

    from safex_cli.errors import SafexError

    try:
        table = pd.read_csv(path)
    except (OSError, ValueError) as e:
        raise SafexError(f"{path} is damaged: not a CSV table ({type(e).__name__}).") from None
    steps = pd.to_numeric(table["step"], errors="coerce") if "step" in table else None
    if steps is None or not np.isfinite(steps.to_numpy(dtype=float)).all():
        raise SafexError(f"{path} is damaged: its step column is missing or not numbers.")
    for column in table.columns:
        values = pd.to_numeric(table[column], errors="coerce")
        if (values.isna() & table[column].notna()).any() or np.isinf(values).any():
            raise SafexError(f"{path} is damaged: its {column} holds a value that is not a number.")
        table[column] = values
    return table.rename(columns=RENAMED_TAGS)
