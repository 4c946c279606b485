"""The training scalars' names as files hold them, read without torch (the report reads them):
the tags renamed since runs were logged under an older name, read and resumed under the new one.
"""

from __future__ import annotations

from pathlib import Path

RENAMED_TAGS = {"explore/proto_loss": "explore/repr_loss"}  # URLB's Proto logs repr_loss


def read_scalars(path: Path):
    """A run's ``scalars.csv`` as a DataFrame, an older run's renamed tags under their new
    names."""
    import pandas as pd

    return pd.read_csv(path).rename(columns=RENAMED_TAGS)
