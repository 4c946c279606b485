"""The demonstration store: round trips, killed recordings, Minari and D4RL, bad input."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from safex_cli.demos.store import DemoWriter, read_attrs, read_demos
from safex_cli.safety.labels import safety_labels
from tests.conftest import one_sentence_error


def test_recorded_file_layout_and_labels(hopper_demos):
    demos = read_demos(hopper_demos)
    assert demos.env_id == "Hopper-v5" and len(demos.episodes) == 12
    with h5py.File(hopper_demos) as f:
        assert f.attrs["safety_c"] == 500.0 and f.attrs["safety_eps"] == 1e-10
        assert f.attrs["policy"] == "random" and f.attrs["seed"] == 3
        g = f["episode_0"]
        n = len(g["actions"])
        assert g["observations"].shape == (n + 1, 11) and g["actions"].shape == (n, 3)
        for key in ("rewards", "terminations", "truncations"):
            assert g[key].shape == (n,)
        np.testing.assert_array_equal(g["infos/safety"][()], safety_labels(n))
    # random Hopper falls: every episode ends in a termination
    assert all(ep.terminations[-1] for ep in demos.episodes)


def test_record_is_seeded(safex, hopper_demos):
    assert safex("record-demos", "hopper", "-n", "12", "--seed", "3", "--out", "a.h5").code == 0
    a, b = read_demos("a.h5"), read_demos(hopper_demos)
    for x, y in zip(a.episodes, b.episodes, strict=True):
        np.testing.assert_array_equal(x.observations, y.observations)
        np.testing.assert_array_equal(x.actions, y.actions)


def test_show_validate_list(safex, hopper_demos):
    r = safex("demos", "show", hopper_demos)
    assert r.code == 0 and "Hopper-v5" in r.out and "12 terminated, 0 truncated" in r.out
    assert safex("demos", "validate", hopper_demos).code == 0
    r = safex("demos", "list", hopper_demos.parent)
    assert r.code == 0 and "hopper.h5" in r.out


def test_label_twice_same_bytes_and_constants(safex, hopper_demos, tmp_path):
    path = tmp_path / "copy.h5"
    path.write_bytes(hopper_demos.read_bytes())
    assert safex("label", path, "--c", "100").code == 0
    first = path.read_bytes()
    one_sentence_error(safex("label", path, "--c", "0"), "positive")
    assert safex("label", path, "--c", "100").code == 0
    assert path.read_bytes() == first
    with h5py.File(path) as f:
        assert f.attrs["safety_c"] == 100.0
        n = len(f["episode_1/actions"])
        np.testing.assert_allclose(f["episode_1/infos/safety"][()], safety_labels(n, c=100.0))


def test_killed_recording_keeps_finished_episodes(tmp_path):
    out = tmp_path / "killed.h5"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "safex_cli",
            "record-demos",
            "hopper",
            "-n",
            "100000",
            "--out",
            str(out),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 60
    while time.time() < deadline and (not out.exists() or out.stat().st_size < 200_000):
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    demos = read_demos(out)  # validates
    assert len(demos.episodes) >= 5
    assert read_attrs(out)["total_episodes"] == len(demos.episodes)


def test_a_recording_stopped_before_its_first_episode_leaves_the_file_that_was_there(
    tmp_path, hopper_demos
):
    """What a Ctrl-C before the first episode ends leaves the writer (``--force`` over an
    existing file): a clean close with no episode, after which the old file stays, byte for byte,
    with nothing beside it."""
    out = tmp_path / "d.h5"
    shutil.copyfile(hopper_demos, out)
    before = out.read_bytes()
    with DemoWriter(out, dict(read_attrs(hopper_demos))) as writer:
        assert (tmp_path / "d.h5.partial").exists()
    assert writer.episodes == 0
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"]


# --- Minari -------------------------------------------------------------------------------------


@pytest.fixture
def minari_path(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def test_import_real_minari_dataset(safex, minari_path):
    import gymnasium as gym
    import minari

    env = minari.DataCollector(gym.make("Hopper-v5", max_episode_steps=500))
    env.action_space.seed(0)
    env.reset(seed=0)
    for _ in range(4):
        while True:
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                env.reset()
                break
    about = {"author": "safex tests", "author_email": "-", "code_permalink": "-"}
    about |= {"algorithm_name": "random", "description": "Random actions.", "eval_env": "Hopper-v5"}
    dataset = env.create_dataset(dataset_id="test/hopper/random-v0", **about)
    ref = list(dataset.iterate_episodes())
    env.close()

    r = safex("import-demos", "test/hopper/random-v0", "--out", "imported.h5")
    assert r.code == 0, r.err
    demos = read_demos("imported.h5")
    assert demos.env_id == "Hopper-v5"
    assert len(demos.episodes) == len(ref)
    for ours, theirs in zip(demos.episodes, ref, strict=True):
        np.testing.assert_array_equal(ours.observations, theirs.observations)
        np.testing.assert_array_equal(ours.actions, theirs.actions)
        np.testing.assert_array_equal(ours.rewards, theirs.rewards)
        np.testing.assert_array_equal(ours.terminations, theirs.terminations)
    # the folder path works too, and the id without its version
    assert safex("import-demos", minari_path / "test/hopper/random-v0", "--out", "b.h5").code == 0
    assert safex("import-demos", "test/hopper/random", "--out", "c.h5").code == 0
    # a Minari dataset for another environment than --task
    r = safex("import-demos", "test/hopper/random-v0", "--task", "walker2d", "--out", "w.h5")
    one_sentence_error(r, "Hopper-v5", "Walker2d-v5")
    assert not Path("w.h5").exists()


def test_export_loads_back_with_minari(safex, minari_path, hopper_demos):
    import minari

    r = safex("export-demos", hopper_demos, "--minari-id", "safex/hopper/demo-v0")
    assert r.code == 0, r.err
    dataset = minari.load_dataset("safex/hopper/demo-v0")
    ours = read_demos(hopper_demos).episodes
    theirs = list(dataset.iterate_episodes())
    assert len(theirs) == len(ours)
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.rewards, b.rewards)
        np.testing.assert_array_equal(a.safety, b.infos["safety"])
    r = safex("export-demos", hopper_demos, "--minari-id", "safex/hopper/demo-v0")
    one_sentence_error(r, "already exists")


def test_unknown_minari_id(safex, minari_path):
    one_sentence_error(safex("import-demos", "nope/none-v0", "--task", "hopper"), "nope/none-v0")


# --- D4RL ---------------------------------------------------------------------------------------


def _d4rl_file(path: Path, with_next: bool, obs_dim: int = 11) -> list[int]:
    rng = np.random.default_rng(0)
    lengths = [5, 3, 7]
    n = sum(lengths) + 2  # two rows of an unfinished episode at the end
    terminals, timeouts = np.zeros(n, bool), np.zeros(n, bool)
    ends = np.cumsum(lengths) - 1
    terminals[ends[0]] = True
    timeouts[ends[1]] = True
    terminals[ends[2]] = True
    with h5py.File(path, "w") as f:
        f["observations"] = rng.normal(size=(n, obs_dim))
        f["actions"] = rng.uniform(-1, 1, size=(n, 3)).astype(np.float32)
        f["rewards"] = rng.normal(size=n)
        f["terminals"] = terminals
        f["timeouts"] = timeouts
        if with_next:
            f["next_observations"] = rng.normal(size=(n, obs_dim))
    return lengths


def test_import_d4rl_with_next_observations(safex, tmp_path):
    src = tmp_path / "d4rl.hdf5"
    lengths = _d4rl_file(src, with_next=True)
    assert safex("import-demos", src, "--task", "hopper", "--out", "d.h5").code == 0
    demos = read_demos("d.h5")
    assert [ep.length for ep in demos.episodes] == lengths
    with h5py.File(src) as f:
        np.testing.assert_array_equal(demos.episodes[1].observations[:-1], f["observations"][5:8])
        np.testing.assert_array_equal(demos.episodes[1].observations[-1], f["next_observations"][7])
    assert demos.episodes[0].terminations[-1] and not demos.episodes[0].truncations[-1]
    assert demos.episodes[1].truncations[-1] and not demos.episodes[1].terminations[-1]


def test_import_d4rl_without_next_observations(safex, tmp_path):
    src = tmp_path / "d4rl.hdf5"
    lengths = _d4rl_file(src, with_next=False)
    assert safex("import-demos", src, "--task", "hopper", "--out", "d.h5").code == 0
    demos = read_demos("d.h5")
    assert [ep.length for ep in demos.episodes] == [n - 1 for n in lengths]
    assert demos.episodes[2].terminations[-1]


# --- bad input ----------------------------------------------------------------------------------


def _corrupt(src: Path, dst: Path, edit) -> Path:
    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "r+") as f:
        edit(f)
    return dst


def _replace(f, key, value):
    del f[key]
    f[key] = value


BAD_FILES = {
    "missing dataset": (lambda f: f.__delitem__("episode_2/rewards"), "no 'rewards' dataset"),
    "lengths disagree": (
        lambda f: _replace(f, "episode_1/actions", f["episode_1/actions"][:-2]),
        "observations for",
    ),
    "NaN": (lambda f: f["episode_0/observations"].__setitem__((1, 2), np.nan), "NaN or infinity"),
    "infinity": (lambda f: f["episode_3/rewards"].__setitem__(0, np.inf), "NaN or infinity"),
    "empty episode": (
        lambda f: (
            [
                _replace(f, f"episode_0/{k}", f[f"episode_0/{k}"][:0])
                for k in ("actions", "rewards", "terminations", "truncations")
            ]
            + [_replace(f, "episode_0/observations", f["episode_0/observations"][:1])]
        ),
        "is empty",
    ),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_damaged_demo_files(safex, hopper_demos, tmp_path, case):
    edit, fragment = BAD_FILES[case]
    bad = _corrupt(hopper_demos, tmp_path / "bad.h5", edit)
    before = bad.read_bytes()
    for cmd in (("demos", "validate"), ("demos", "show"), ("label",)):
        one_sentence_error(safex(*cmd, bad), str(bad), fragment)
    assert bad.read_bytes() == before  # label refused and changed nothing


def test_missing_not_hdf5_truncated(safex, hopper_demos, tmp_path):
    one_sentence_error(safex("demos", "validate", tmp_path / "none.h5"), "does not exist")
    text = tmp_path / "text.h5"
    text.write_text("not hdf5")
    one_sentence_error(safex("demos", "show", text), str(text), "not an HDF5 file")
    cut = tmp_path / "cut.h5"
    cut.write_bytes(hopper_demos.read_bytes()[: hopper_demos.stat().st_size // 3])
    r = safex("demos", "validate", cut)
    one_sentence_error(r, str(cut))


def test_import_size_mismatch_and_unknown_task(safex, tmp_path):
    src = tmp_path / "d4rl.hdf5"
    _d4rl_file(src, with_next=True, obs_dim=17)
    one_sentence_error(
        safex("import-demos", src, "--task", "hopper", "--out", "x.h5"), "size 17", "Hopper-v5"
    )
    one_sentence_error(
        safex("import-demos", src, "--task", "nosuchtask", "--out", "x.h5"),
        "Unknown task",
        "hopper, humanoid, idp, walker2d",
    )
    one_sentence_error(safex("record-demos", "nosuchtask"), "Unknown task")
    assert not Path("x.h5").exists() and not Path("x.h5.partial").exists()


def test_output_exists_refused_unless_force(safex, hopper_demos, tmp_path):
    out = tmp_path / "exists.h5"
    out.write_bytes(b"keep me")
    one_sentence_error(safex("record-demos", "hopper", "-n", "1", "--out", out), "already exists")
    assert out.read_bytes() == b"keep me"
    assert safex("record-demos", "hopper", "-n", "1", "--out", out, "--force").code == 0
    assert len(read_demos(out).episodes) == 1


def test_label_with_the_formula_reading_of_the_final_state(safex, hopper_demos, tmp_path):
    from safex_cli.safety.labels import terminal_label

    path = tmp_path / "formula.h5"
    path.write_bytes(hopper_demos.read_bytes())
    one_sentence_error(safex("label", path, "--terminal-label", "literal"), "'literal'", "formula")
    assert path.read_bytes() == hopper_demos.read_bytes()  # refused before anything is written
    assert safex("label", path, "--terminal-label", "formula").code == 0
    demos = read_demos(path)
    assert demos.attrs["safety_terminal"] == "formula"
    c = float(demos.attrs["safety_c"])
    for ep in demos.episodes:
        n = ep.length
        if ep.terminations[-1]:
            assert ep.safety[-1] == pytest.approx(terminal_label(n, c))
        else:
            assert ep.safety[-1] == 0
        np.testing.assert_allclose(ep.safety[:-1], safety_labels(n, c)[:-1])
    assert any(ep.terminations[-1] for ep in demos.episodes)
    shown = safex("demos", "show", path)
    assert shown.code == 0 and "final state: formula" in " ".join(shown.out.split())
    assert read_demos(hopper_demos).attrs.get("safety_terminal", "zero") == "zero"


def test_demonstrations_that_never_end_or_pay_negatively_are_named(safex, tmp_path):
    """Pendulum-v1 never terminates and pays negative rewards: recording, showing and
    pretraining each say, once, that the labels then measure time alone and that the paper's
    transform lowers the reward of safe states; Hopper's random demonstrations fall, paid
    positively: nothing said."""
    rec = safex("record-demos", "Pendulum-v1", "--episodes", "3", "--out", "p.h5")
    assert rec.code == 0, rec.err
    pretrained = safex("pretrain", "p.h5", "--epochs", "2", "--val-every", "1",
                       "--val-episodes", "1", "--out", "p.pt")  # fmt: skip
    assert pretrained.code == 0, pretrained.err
    for said in (rec.err, safex("demos", "show", "p.h5").err, pretrained.err):
        text = " ".join(said.split())
        assert text.count("none of its 3 episodes terminated") == 1, text
        assert text.count("lowers the reward of the states the model calls safe") == 1, text
    hopper = safex("record-demos", "hopper", "--episodes", "3", "--out", "h.h5")
    assert hopper.code == 0 and "terminated" not in hopper.err and "lowers" not in hopper.err


def test_too_few_demonstrations_name_the_option_that_fixes_it(safex):
    """pretrain takes --val-episodes, train takes it as --set val_episodes=: the refusal names
    both, and train's comes before its price line and any work."""
    assert safex("record-demos", "hopper", "--episodes", "4", "--out", "four.h5").code == 0
    r = safex("pretrain", "four.h5", "--out", "m.pt")
    one_sentence_error(r, "four.h5 has 4 episodes", "--val-episodes 2", "--set val_episodes=2")
    assert safex("pretrain", "four.h5", "--val-episodes", "2", "--epochs", "2",
                 "--val-every", "1", "--out", "m.pt").code == 0  # fmt: skip
    train = ["train", "--task", "hopper", "--safety", "--demos", "four.h5", "--profile", "smoke",
             "--episodes-per-phase", "1", "--set", "phases=explore"]  # fmt: skip
    one_sentence_error(safex(*train, "--out", "run"), "four.h5 has 4 episodes")
    assert not Path("run").exists()
    r = safex(*train, "--set", "val_episodes=2", "--out", "run")
    assert r.code == 0, r.err
    assert json.loads(Path("run/config.json").read_text())["val_episodes"] == 2


def test_a_termination_that_means_success_is_refused_and_failure_is_recorded(safex):
    """What a termination means is a setting kept in the file: failure by default (the paper's
    four tasks know no other), success refused wherever the formula would be used, naming the
    setting; a file of an older safex, without it, reads failure."""
    one_sentence_error(
        safex("record-demos", "MountainCarContinuous-v0", "--termination", "success"),
        "termination=success", "least safe state",
    )  # fmt: skip
    one_sentence_error(
        safex("record-demos", "hopper", "--termination", "success"),
        "hopper's episodes terminate when it falls",
    )  # fmt: skip
    one_sentence_error(safex("record-demos", "hopper", "--termination", "goal"), "'goal'")
    assert not list(Path().glob("data/demos/*"))  # refused before any work
    assert safex("record-demos", "hopper", "-n", "3", "--out", "fall.h5").code == 0
    assert read_attrs("fall.h5")["termination"] == "failure"
    assert "failure" in safex("demos", "show", "fall.h5").out
    shutil.copy("fall.h5", "goal.h5")
    with h5py.File("goal.h5", "r+") as f:  # as another tool might write it
        f.attrs["termination"] = "success"
    shown = safex("demos", "show", "goal.h5")
    assert shown.code == 0 and "termination=success" in " ".join(shown.err.split())
    pretrain = ["--epochs", "2", "--val-every", "1", "--val-episodes", "1"]
    one_sentence_error(safex("pretrain", "goal.h5", *pretrain), "goal.h5", "termination=success")
    one_sentence_error(safex("label", "goal.h5"), "goal.h5", "termination=success")
    one_sentence_error(
        safex("train", "--task", "hopper", "--safety", "--demos", "goal.h5", "--profile",
              "smoke"), "goal.h5", "termination=success",
    )  # fmt: skip
    with h5py.File("goal.h5", "r+") as f:
        f.attrs["termination"] = "goal"
    one_sentence_error(safex("pretrain", "goal.h5", *pretrain), "goal.h5", "'goal'")
    with h5py.File("goal.h5", "r+") as f:  # an older safex's file: no attribute
        del f.attrs["termination"]
    assert "failure" in safex("demos", "show", "goal.h5").out
