"""A grid on a two-node Ray cluster with no shared run folder: runs live in --storage, workers
work in their own scratch folders, a worker killed mid-run is retried and resumes from the
storage copy, and the report on the storage folder equals a local grid's."""

from __future__ import annotations

import csv
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from safex_cli.grid import GridSpec, run_grid
from safex_cli.report.render import make_report

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.xdist_group("ray")  # one Ray at a time (conftest.py)
SPEC = dict(
    tasks=["hopper"],
    algos=["sac"],
    seeds=[0, 1],
    variants=[False],
    profile="smoke",
    episodes_per_phase=8,
)


def rows(path: Path) -> list[dict]:
    with open(path) as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def _workers() -> list[int]:
    """Pids of the Ray worker processes running a grid's run."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if b"_execute_on_ray" in cmdline:
                pids.append(int(entry.name))
    return pids


def _worker_of(run: Path) -> int | None:
    """The Ray worker running the run whose working folder is ``run``: the one holding a file
    of it open (its episode log is open for the whole run)."""
    for pid in _workers():
        try:
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith(str(run) + os.sep):
                return pid
    return None


def test_cluster_grid_with_storage_survives_a_killed_worker(tmp_path, monkeypatch):
    from ray.cluster_utils import Cluster

    monkeypatch.chdir(tmp_path)
    # two workers of one thread each, as on the cluster: the same threads, the same numbers
    reference = run_grid(GridSpec(**SPEC, experiment="local"), workers=2, progress=False)
    assert [r["status"] for r in reference] == ["done", "done"]

    storage = tmp_path / "storage"
    monkeypatch.setenv("SAFEX_SCRATCH", str(tmp_path / "scratch"))  # the nodes inherit it
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    results: list = []
    spec = GridSpec(**SPEC, experiment="c", storage=str(storage))
    grid = threading.Thread(
        target=lambda: results.extend(
            run_grid(spec, "ray", workers=2, address=cluster.address, progress=False)
        )
    )
    try:
        grid.start()
        # kill the worker of a run that has a checkpoint in storage and is not finished (that
        # run's worker, not another's: a run killed before its first copy starts afresh)
        deadline, killed = time.time() + 240, None
        while killed is None and time.time() < deadline and grid.is_alive():
            for seed in (0, 1):
                run = storage / "c/hopper/sac" / f"seed-{seed}"
                log = run / "episodes.csv"
                worker = _worker_of(tmp_path / "scratch" / "c/hopper/sac" / f"seed-{seed}")
                if (
                    (run / "checkpoint.pt").exists()
                    and not (run / "done").exists()
                    and log.exists()
                    and len(log.read_text().splitlines()) > 5
                    and worker is not None
                ):
                    killed = worker
                    os.kill(killed, signal.SIGKILL)
                    break
            time.sleep(0.05)
        grid.join(timeout=300)
    finally:
        ray.shutdown()
        cluster.shutdown()
    assert killed is not None, "no worker was caught mid-run"
    assert [r["status"] for r in results] == ["done", "done"], results
    assert any(r.get("resumed") for r in results)  # the retried run resumed from storage
    for seed in (0, 1):
        here = Path("results/local/hopper/sac") / f"seed-{seed}" / "episodes.csv"
        there = storage / "c/hopper/sac" / f"seed-{seed}" / "episodes.csv"
        assert rows(there) == rows(here), seed
    # the storage folder holds no worker's scratch, and its report equals the local one
    assert not list(storage.rglob("*.part")) and (tmp_path / "scratch").is_dir()
    local = make_report(Path("results/local"), Path("r-local")).files["table_md"]
    stored = make_report(storage / "c", Path("r-stored")).files["table_md"]
    assert local.read_text() == stored.read_text()
