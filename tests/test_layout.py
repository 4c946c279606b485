"""The imports follow the data flow: demonstrations and the safety model do not depend on
training or on the agents; the shared building blocks (nets.py) are their own module."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize(
    "module, must_not_import",
    [
        ("safex_cli.demos.record", ("safex_cli.train", "safex_cli.agents")),
        ("safex_cli.demos.store", ("safex_cli.train", "safex_cli.agents", "safex_cli.safety.m")),
        ("safex_cli.safety.model", ("safex_cli.train", "safex_cli.agents")),
        # the label formula (safety/labels.py) comes before both: the buffer labels episodes
        ("safex_cli.agents.sac", ("safex_cli.train", "safex_cli.safety.m", "safex_cli.demos")),
        ("safex_cli.report.render", ("safex_cli.train", "torch")),
    ],
)
def test_a_module_does_not_pull_in_the_stages_after_it(module, must_not_import):
    code = (
        f"import sys, {module}\n"
        f"bad = [m for m in sys.modules if m.startswith({must_not_import!r})]\n"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"{module} imports {out.stdout.strip()}"
