"""The typed configuration: --set reaches the learners and config.json, bad keys and values are
refused, resume holds the settings fixed, a grid's [set] reaches its runs, profiles are values."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from safex_cli.agents.base import make_module
from safex_cli.agents.sac_fast import FastSAC as SAC
from safex_cli.config import PROFILES, SETTINGS, config_from_dict, make_config, settable
from safex_cli.errors import SafexError
from tests.conftest import one_sentence_error

SMOKE = ["--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "2"]


def test_set_reaches_the_optimisers_and_modules():
    cfg = make_config(
        "hopper",
        "proto",
        settings={"sac.lr": "1e-3", "sac.hidden": "64", "proto.topk": "5", "proto.lr": "2e-4"},
    )
    agent = SAC(11, 3, -torch.ones(3).numpy(), torch.ones(3).numpy(), cfg.sac)
    assert agent.critic_opt.lr == 1e-3 and agent.actor_opt.lr == 1e-3  # the backend's
    assert agent.actor.mlp.weights[0].shape[-1] == 64
    proto = make_module(cfg, 11, 3, torch.device("cpu"))
    assert proto.topk == 5 and proto.optimiser().lr == 2e-4
    l2e = make_module(make_config("hopper", "l2e", settings={"l2e.hidden": 32}), 11, 3, "cpu")
    assert l2e.models.hidden == 32


def test_set_on_the_command_line_is_saved_whole(safex):
    r = safex("train", *SMOKE, "--out", "run", "--set", "sac.gamma=0.9", "--set", "warmup_steps=10")
    assert r.code == 0, r.err
    saved = json.loads(Path("run/config.json").read_text())
    assert saved["sac"]["gamma"] == 0.9 and saved["warmup_steps"] == 10
    # every setting is in the file, sections included
    flat = {f"{k}.{n}" for k, v in saved.items() if isinstance(v, dict) for n in v}
    assert {s.key for s in SETTINGS.values() if "." in s.key} == flat
    assert config_from_dict(saved).sac.gamma == 0.9


@pytest.mark.parametrize(
    "assignment, fragment",
    [
        ("sac.lrr=1", "Unknown setting 'sac.lrr' in --set (did you mean 'sac.lr'?)"),
        ("sac=1", "Unknown setting 'sac'"),
        ("sac.lr=fast", "sac.lr (--set) must be a finite number > 0, not 'fast'"),
        ("sac.lr=nan", "must be a finite number"),
        ("sac.lr=-1", "sac.lr must be a finite number > 0, not -1.0"),
        ("sac.gamma=1", "sac.gamma must be a finite number >= 0 and < 1"),
        ("shaping.learn=maybe", "shaping.learn (--set) must be true or false"),
        ("proto.topk=2.5", "proto.topk (--set) must be an integer >= 1"),
        ("seed=3", "part of the run's identity"),
        ("lr", "--set takes KEY=VALUE"),
    ],
)
def test_bad_settings_are_refused(safex, assignment, fragment):
    one_sentence_error(safex("train", *SMOKE, "--out", "run", "--set", assignment), fragment)
    assert not Path("run").exists()


def test_resume_holds_the_settings(safex, tmp_path):
    args = [*SMOKE, "--out", "run", "--set", "sac.tau=0.01", "--max-env-steps", "30"]
    assert safex("train", *args).code == 0
    (Path("run") / "done").unlink()  # as if it had been stopped after its last checkpoint
    one_sentence_error(
        safex("train", *SMOKE, "--out", "run", "--resume", "--set", "sac.tau=0.02"),
        "sac.tau=0.02 contradicts the run in run, which has 0.01",
    )
    # the same value, or a setting that may change, is accepted
    r = safex(
        "train", *SMOKE, "--out", "run", "--resume", "--set", "sac.tau=0.01", "--threads", "1"
    )
    assert r.code == 0, r.err


def test_old_config_files_read_with_section_defaults():
    cfg = config_from_dict({"task": "hopper", "env_id": "Hopper-v5", "warmup_steps": 7})
    assert cfg.warmup_steps == 7 and cfg.sac.lr == 3e-4 and cfg.shaping.learn is True


def test_profiles_are_values_of_the_configuration():
    for name, profile in PROFILES.items():
        cfg = make_config("hopper", profile=name)
        for key, value in profile.settings.items():
            assert getattr(cfg, key) == value, (name, key)
    with pytest.raises(SafexError, match="Unknown setting"):
        make_config("hopper", settings={"episodes": 3})


def test_settings_command_lists_every_setting_with_its_default(safex):
    r = safex("settings")
    assert r.code == 0
    text = r.out
    for s in settable():
        assert s.key in text
    assert "proto.queue_size" in text and "2048" in text
    r = safex("settings", "--profile", "medium")
    assert r.code == 0 and "100000" in r.out  # the medium buffer, not the default 1000000
    one_sentence_error(safex("settings", "--profile", "huge"), "Unknown profile 'huge'")


def test_grid_toml_set_reaches_every_run(safex):
    Path("g.toml").write_text(
        'tasks = ["hopper"]\nalgos = ["sac"]\nvariants = [false]\nseeds = [0, 1]\n'
        'profile = "smoke"\nepisodes_per_phase = 1\n\n[set]\nsac.gamma = 0.95\n'
    )
    r = safex("grid", "--config", "g.toml", "--workers", "1", "--set", "warmup_steps=20")
    assert r.code == 0, r.out + r.err
    for seed in (0, 1):
        saved = json.loads(Path(f"results/default/hopper/sac/seed-{seed}/config.json").read_text())
        assert saved["sac"]["gamma"] == 0.95 and saved["warmup_steps"] == 20
    Path("bad.toml").write_text('tasks = ["hopper"]\n[set]\nsac.gama = 0.9\n')
    one_sentence_error(
        safex("grid", "--config", "bad.toml"), "Unknown setting 'sac.gama'", "'sac.gamma'?"
    )


def test_frozen_safety_model_is_left_as_pretrained(safex, hopper_demos):
    pretrain_args = ["--epochs", "5", "--val-every", "5", "--val-episodes", "2", "--out", "m.pt"]
    assert safex("pretrain", hopper_demos, *pretrain_args).code == 0
    args = [*SMOKE, "--safety", "--safety-model", "m.pt"]
    assert safex("train", *args, "--out", "frozen", "--set", "shaping.learn=false").code == 0
    assert safex("train", *args, "--out", "learning").code == 0
    before = torch.load("m.pt", weights_only=True)["state_dict"]["mlp.weights.1"]

    def after(run: str) -> torch.Tensor:
        state = torch.load(Path(run) / "checkpoint.pt", weights_only=True)
        return state["rewards"]["safety"]["model"]["mlp.weights.1"]

    assert torch.equal(after("frozen"), before)
    assert not torch.equal(after("learning"), before)


def test_the_whole_table_at_the_medium_scale_is_a_profile_of_reproduce():
    from safex_cli.grid import reproduce_spec

    spec = reproduce_spec("medium-table1")
    assert (len(spec.tasks), len(spec.algos), len(spec.seeds), len(spec.variants)) == (4, 3, 5, 2)
    assert PROFILES["medium-table1"].settings == PROFILES["medium"].settings  # what runs compute
    assert spec.demos_dir == "data/demos/medium-table1" and spec.experiment == "medium-table1"


def test_safex_threads_is_the_threads_default_and_a_bad_value_is_refused(tmp_path):
    """SAFEX_THREADS sets the threads of a command not told them (recorded in config.json and
    provenance.json); one that is not a whole number of at least 1 is refused before any work."""
    import os
    import subprocess
    import sys

    def safex(value: str, *args: str) -> subprocess.CompletedProcess:
        env = {**os.environ, "SAFEX_THREADS": value}
        cmd = [sys.executable, "-m", "safex_cli", *args]
        return subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)

    assert safex("3", "train", *SMOKE, "--out", "run").returncode == 0
    assert json.loads((tmp_path / "run" / "config.json").read_text())["threads"] == 3
    provenance = json.loads((tmp_path / "run" / "provenance.json").read_text())
    assert provenance["segments"][0]["threads"] == 3, provenance
    for bad in ("0", "two"):
        r = safex(bad, "train", *SMOKE, "--out", "refused")
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert f"SAFEX_THREADS must be a whole number of at least 1, not '{bad}'" in r.stderr
        assert not (tmp_path / "refused").exists()


def test_a_tuple_for_an_environment_argument_is_refused_with_the_list_that_works(safex):
    r = safex("train", "--task", "hopper", "--profile", "smoke", "--set",
              "env_kwargs.healthy_z_range=(0.5,100)")  # fmt: skip
    one_sentence_error(r, "must be a TOML literal", "env_kwargs.healthy_z_range=[0.5, 100]")
