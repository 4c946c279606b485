"""The imports follow the data flow: demonstrations and the safety model do not depend on
training or on the agents; the shared building blocks (nets.py) are their own module."""

from __future__ import annotations

import subprocess
import sys

# module: the packages it must not pull in (the label formula, safety/labels.py, comes before
# the buffer and the demonstrations, so it is allowed; the safety model and shaping are not)
RULES = {
    "safex_cli.demos.record": ["safex_cli.train", "safex_cli.agents"],
    # the store reads and writes files: no run configuration (demos/whole.py holds that half)
    "safex_cli.demos.store": [
        "safex_cli.train", "safex_cli.agents", "safex_cli.safety.m", "safex_cli.config"
    ],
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


def _imports(path, modules: set[str]) -> set[str]:
    """The safex modules a file imports, at its top or inside a function (not for type hints
    alone): an import inside a function still runs, and a circle through one is still a circle."""
    import ast

    tree = ast.parse(path.read_text())
    hints = {
        id(n)
        for node in tree.body
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
        for n in ast.walk(node)
    }
    found = set()
    for node in ast.walk(tree):
        if id(node) in hints:
            continue
        if isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return found & modules


def test_no_import_circle():
    from pathlib import Path

    root = Path(__file__).parents[1] / "safex_cli"
    files = {
        ".".join(p.relative_to(root.parent).with_suffix("").parts).removesuffix(".__init__"): p
        for p in root.rglob("*.py")
    }
    graph = {m: _imports(p, set(files)) for m, p in files.items()}
    done: set[str] = set()

    def visit(module: str, path: list[str]) -> None:
        if module in path:
            raise AssertionError(
                "import circle: " + " -> ".join([*path[path.index(module) :], module])
            )
        if module in done:
            return
        for nxt in graph[module]:
            visit(nxt, [*path, module])
        done.add(module)

    for module in graph:
        visit(module, [])
    assert graph["safex_cli.config"] and graph["safex_cli.train"]  # the graph was read


# the rules of the data flow, which no import anywhere in the file may break (the command
# line's and the report's rules are about what starting them loads: they import late on purpose)
FLOW = ("safex_cli.demos.record", "safex_cli.demos.store", "safex_cli.safety.model",
        "safex_cli.agents.sac")  # fmt: skip


def test_no_banned_import_hides_inside_a_function():
    """RULES read what importing a module pulls in; a function's own import runs only when it is
    called, so each module's imports anywhere in its file are read too (the store once imported
    the run configuration inside a function)."""
    from pathlib import Path

    root = Path(__file__).parents[1]
    modules = {
        ".".join(p.relative_to(root).with_suffix("").parts)
        for p in (root / "safex_cli").rglob("*.py")
    }
    for module in FLOW:
        banned = RULES[module]
        path = root / (module.replace(".", "/") + ".py")
        found = _imports(path, modules | {"torch", "gymnasium"})
        hits = sorted(m for m in found if m.startswith(tuple(banned)))
        assert not hits, f"{module} imports {hits} inside a function"


def test_a_report_of_safety_runs_loads_no_torch(tmp_path):
    """RULES read what importing a module pulls in; reading +safety runs must not pull torch in
    either (their shaping form is named from the configuration, not from the module that
    computes it)."""
    from pathlib import Path

    runs = Path(__file__).parents[1] / "docs" / "results" / "medium" / "runs"
    code = (
        "import sys; from pathlib import Path; from safex_cli.report.render import make_report; "
        f"make_report(Path({str(runs)!r}), Path({str(tmp_path / 'out')!r}), figures=False); "
        "print('torch' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "+safety runs shape the reward" in (tmp_path / "out" / "report.md").read_text()
    assert done.stdout.strip() == "False"


def test_a_backend_is_chosen_in_one_place():
    """Each learner's plain file stands alone, and so does every other module: the backend
    beneath a plain class is named by ``BACKEND``'s string, imported only by ``backends.pick``,
    so no module of safex_cli imports a backend but another backend (every run, price and
    pretraining gets its class from ``pick``; the tests and benchmarks, which measure one
    implementation against another, name theirs)."""
    import importlib
    import inspect
    from pathlib import Path

    from safex_cli.agents.sac import SAC
    from safex_cli.algorithms import REGISTRY
    from safex_cli.safety.learner import SafetyLearner, SafetyModel

    root = Path(__file__).parents[1]
    plains = [SAC, SafetyLearner, SafetyModel]
    for entry in REGISTRY.values():
        if entry.module is not None:
            where = entry.module.split(":")[0]
            plains += [c for _, c in inspect.getmembers(importlib.import_module(where),
                                                         inspect.isclass)
                       if c.__module__ == where and getattr(c, "BACKEND", None)]  # fmt: skip
    backends = {c.BACKEND.split(":")[0] for c in plains if getattr(c, "BACKEND", None)}
    assert len(backends) >= 4  # SAC's, Proto's, L2E's, the safety model's and its learner's
    for path in (root / "safex_cli").rglob("*.py"):
        module = ".".join(path.relative_to(root).with_suffix("").parts)
        if module not in backends:
            assert not _imports(path, backends), f"{path} imports {_imports(path, backends)}"
