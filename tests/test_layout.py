"""The imports follow the data flow: demonstrations and the safety model do not depend on
training or on the agents; the shared building blocks (nets.py) are their own module."""

from __future__ import annotations

import subprocess
import sys

# module: the packages it must not pull in (the label formula, safety/labels.py, comes before
# the buffer and the demonstrations, so it is allowed; the safety model and shaping are not)
RULES = {
    "safex_cli.demos.record": ["safex_cli.train", "safex_cli.agents"],
    "safex_cli.demos.store": ["safex_cli.train", "safex_cli.agents", "safex_cli.safety.m"],
    "safex_cli.safety.model": ["safex_cli.train", "safex_cli.agents"],
    "safex_cli.agents.sac": ["safex_cli.train", "safex_cli.safety.m", "safex_cli.demos"],
    "safex_cli.report.render": ["safex_cli.train", "torch"],
    # the command line and its help texts (read from the configuration) start without torch
    "safex_cli.cli": ["torch", "gymnasium", "safex_cli.train"],
}


def test_a_module_does_not_pull_in_the_stages_after_it():
    # one interpreter per module (what one import pulls in must not hide another's), side by side
    procs = {}
    for module, banned in RULES.items():
        prefixes = tuple(banned)
        code = (
            f"import sys, {module}; print([m for m in sys.modules if m.startswith({prefixes!r})])"
        )
        procs[module] = subprocess.Popen(
            [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
    for module, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        assert out.strip() == "[]", f"{module} imports {out.strip()}"
