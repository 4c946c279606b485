"""The safety model: pretraining, the kept checkpoint, the transform, learning alongside, input."""

from __future__ import annotations

import copy
import csv
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from safex_cli.demos.store import read_attrs, read_demos
from safex_cli.safety.labels import safety_of_steps
from safex_cli.safety.learner import SafetyLearner, SafetyModel, in_layout
from safex_cli.safety.learner_fast import FastSafetyLearner, FastSafetyModel
from safex_cli.safety.model import (
    load_safety_model,
    pretrain,
    rank_corr,
)
from safex_cli.safety.shaping import alpha_at, shape, shape_sign_aware
from safex_cli.scalars import OwnStates
from tests.conftest import one_sentence_error
from tests.test_train import kill_and_resume, rows


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    """40 Hopper demonstrations of a SAC demonstrator trained for 4000 steps: non-optimal, as in
    the paper (it falls after about 100 steps), recorded with its stochastic policy."""
    from safex_cli.demonstrators import record_demos

    folder = tmp_path_factory.mktemp("safety")
    cwd = os.getcwd()
    os.chdir(folder)  # the demonstrator's run goes to ./data/demonstrators
    try:
        return record_demos(
            "hopper",
            episodes=40,
            policy="sac",
            demonstrator_steps=4000,
            seed=11,
            out=folder / "hopper.h5",
            progress=False,
        ).resolve()
    finally:
        os.chdir(cwd)


@pytest.fixture(scope="module")
def pretrained(demos, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "safety.pt"
    return pretrain(
        demos,
        epochs=150,
        val_every=10,
        val_episodes=8,
        seed=0,
        out=out,
        batch_size=256,
        progress=False,
    )


def test_pretrained_model_ranks_early_states_above_late(pretrained, demos):
    """Within each held-out episode, predictions order the states as the labels do.

    (Across episodes the label's N/C factor is not visible in a state: all episodes start alike.)
    """
    model, meta = load_safety_model(pretrained.model_path, "Hopper-v5", 11)
    data = read_demos(demos)

    def held_out_rank_corrs(net) -> list[float]:
        rhos = []
        for k in meta["val_episodes"]:
            ep = data.episodes[k]
            with torch.no_grad():
                pred = net(torch.from_numpy(ep.observations.astype(np.float32))).numpy()
            rhos.append(pd.Series(pred).corr(pd.Series(ep.safety), method="spearman"))
        return rhos

    rhos = held_out_rank_corrs(model)
    # The demonstrator's 4000 steps train differently on each CPU's kernels and thread count, so
    # the level is a machine's (0.73 on an AMD EPYC with the suite's one torch thread, 0.96 with
    # two, above 0.8 on the Intel Xeons); what pretraining must add is measured against the same
    # model, its normaliser kept, with the layers it started from.
    untrained, _ = load_safety_model(pretrained.model_path, "Hopper-v5", 11, SafetyModel)
    torch.manual_seed(0)
    for layer in untrained.net:
        if isinstance(layer, torch.nn.Linear):
            layer.reset_parameters()
    untrained_rhos = held_out_rank_corrs(untrained)
    # 0.73 against 0.51 there: a state alone already tells early from late in part
    assert np.mean(rhos) > max(0.6, np.mean(untrained_rhos) + 0.1), (rhos, untrained_rhos)
    assert not set(meta["val_episodes"]) & set(meta["train_episodes"])
    # pretrain.csv's and the model's rank correlation is this one: theta against -i
    assert meta["best_val_rank_corr"] == pytest.approx(np.mean(rhos))
    assert pretrained.val_rank_corr == pytest.approx(np.mean(rhos))


def test_rank_corr_says_how_the_model_orders_an_episodes_states():
    assert rank_corr(np.array([0.9, 0.5, 0.4, 0.1])) == pytest.approx(1.0)  # as the labels do
    assert rank_corr(np.array([0.1, 0.2, 0.3, 0.4])) == pytest.approx(-1.0)  # rising to the fall
    assert rank_corr(np.array([0.3, 0.1, 0.2])) == pytest.approx(0.5)
    assert np.isnan(rank_corr(np.array([0.2]))) and np.isnan(rank_corr(np.full(5, 0.2)))
    own = OwnStates()
    assert own.take() == ["", "", ""]  # a window with no finished episode
    own.add(np.array([0.9, 0.5, 0.1]))
    own.add(np.array([0.7]))  # no rank correlation, but its prediction counts in the extremes
    own.add(np.array([0.1, 0.2, 0.3]))
    copy = OwnStates()
    copy.load_state_dict(own.state_dict())
    assert own.take() == pytest.approx([0.0, 0.1, 0.9]) and own.take() == ["", "", ""]
    assert copy.take() == pytest.approx([0.0, 0.1, 0.9])  # what a checkpoint restores


def test_kept_checkpoint_is_the_best_validation_one(pretrained):
    folder = pretrained.model_path.parent
    with open(folder / "pretrain.csv") as f:
        history = list(csv.DictReader(f))
    assert len(history) == 150
    val = {int(r["epoch"]): float(r["val_loss"]) for r in history if r["val_loss"]}
    assert sorted(val) == list(range(10, 151, 10))
    ranks = {int(r["epoch"]): float(r["val_rank_corr"]) for r in history if r["val_rank_corr"]}
    assert sorted(ranks) == sorted(val) and all(-1 <= v <= 1 for v in ranks.values())
    best_epoch = min(val, key=val.get)
    assert pretrained.best_epoch == best_epoch
    assert pretrained.best_val_loss == pytest.approx(val[best_epoch])
    png = (folder / "pretrain.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_transform_and_alpha_schedule():
    assert alpha_at(0, 100) == 1.0
    assert alpha_at(50, 100) == 0.5
    assert alpha_at(100, 100) == 0.0 and alpha_at(150, 100) == 0.0
    r, s = torch.tensor([2.0, -1.0, 0.0]), torch.tensor([0.5, 1.0, 0.7])
    torch.testing.assert_close(shape(r, torch.tensor(1.0), s), torch.tensor([3.0, -2.0, 0.0]))
    torch.testing.assert_close(shape(r, torch.tensor(0.5), s), torch.tensor([2.5, -1.5, 0.0]))
    torch.testing.assert_close(shape(r, torch.tensor(0.0), s), r)


def test_learner_backend_step_matches_the_plain_step_and_ignores_unlabelled():
    """The hand-written step and the plain one (nn.Linear, autograd, torch.optim.Adam), three
    steps from the same weights: the same weights, predictions and losses; a batch of no
    labelled state moves neither."""
    torch.manual_seed(0)
    model = FastSafetyModel(4, hidden=16)
    ref = SafetyModel(4, hidden=16)
    ref.load_state_dict(model.state_dict())  # the backend's layout, loaded by the plain module
    learner, twin = FastSafetyLearner(model, lr=1e-2), SafetyLearner(ref, lr=1e-2)
    obs, target = torch.randn(8, 4), torch.rand(8)
    weight = torch.tensor([1.0, 1, 0, 1, 0, 1, 1, 1])
    for w in (weight, torch.zeros(8), weight):
        (pred, loss), (ref_pred, ref_loss) = (
            x.step(obs, target, w, with_loss=True) for x in (learner, twin)
        )
        torch.testing.assert_close(pred, ref_pred)
        torch.testing.assert_close(loss, ref_loss)
        mine = in_layout(model.state_dict(), batched=False)
        for key, value in ref.state_dict().items():
            torch.testing.assert_close(mine[key], value)
    assert learner.opt.steps[0] == 2 and twin.opt.state[ref.net[0].weight]["step"] == 2
    back = FastSafetyModel(4, hidden=16)
    back.load_state_dict(ref.state_dict())  # and the plain layout, loaded by the backend
    torch.testing.assert_close(back(obs), model(obs))


def test_the_plain_learner_resumes_a_checkpoint_made_on_the_backends_layout():
    """A run checkpoint of the plain learner from before its network was nn.Linear layers
    (Adam over the backend's parameters, (1, in, out)) resumes: the next step is the one the
    older learner would have taken."""
    torch.manual_seed(0)
    older = FastSafetyModel(4, hidden=16)
    opt = torch.optim.Adam(older.mlp.parameters(), lr=1e-2)  # the older plain learner's
    obs, target = torch.randn(8, 4), torch.rand(8)
    for _ in range(2):
        opt.zero_grad()
        ((older(obs) - target) ** 2).mean().backward()
        opt.step()
    saved = copy.deepcopy({"model": older.state_dict(), "opt": opt.state_dict()})  # as on disk
    resumed = SafetyLearner(SafetyModel(4, hidden=16), lr=1e-2)
    resumed.load_state_dict(saved)
    opt.zero_grad()
    ((older(obs) - target) ** 2).mean().backward()
    opt.step()
    resumed.step(obs, target)
    assert resumed.opt.state[resumed.model.net[0].weight]["step"] == 3
    for key, value in in_layout(older.state_dict(), batched=False).items():
        torch.testing.assert_close(resumed.model.state_dict()[key], value)


@pytest.mark.parametrize("compiled", [False, True])
def test_learner_takes_no_step_on_a_batch_with_no_labelled_state(compiled):
    torch.manual_seed(0)
    learner = FastSafetyLearner(FastSafetyModel(4, hidden=16), lr=1e-2)
    obs, target = torch.randn(8, 4), torch.rand(8)
    # aot_eager: Dynamo's trace and AOT autograd's functionalisation, where a data-dependent
    # skip would go wrong, without Inductor's code generation (20 s of the suite, same graph)
    step = torch.compile(learner.step, backend="aot_eager") if compiled else learner.step
    step(obs, target, torch.ones(8))  # momentum to coast on

    def state() -> list[torch.Tensor]:
        opt = learner.opt
        return [t.clone() for t in (*opt.params, *opt.exp_avg, *opt.exp_avg_sq, *opt.steps)]

    before = state()
    step(obs, target, torch.zeros(8))
    for a, b in zip(state(), before, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    step(obs, target, torch.ones(8))
    assert not torch.equal(learner.opt.params[0], before[0])
    assert learner.opt.steps[0] == 2


SAFE = [
    "--task",
    "hopper",
    "--profile",
    "smoke",
    "--episodes-per-phase",
    "10",
    "--checkpoint-every",
    "3",
    "--safety",
]


def test_train_with_safety_learns_alongside_and_resumes(safex, demos, pretrained, tmp_path):
    model_path = pretrained.model_path
    ref = tmp_path / "ref"
    r = safex("train", *SAFE, "--safety-model", model_path, "--out", ref)
    assert r.code == 0, r.err
    log = rows(ref)
    alphas = [float(x["alpha"]) for x in log]
    assert alphas[:10] == [1 - k / 10 for k in range(10)] and alphas[10:] == [0.0] * 10
    assert all(x["mean_safety"] != "" for x in log)
    # learning alongside changed the model
    state = torch.load(ref / "checkpoint.pt", weights_only=True)["rewards"]["safety"]["model"]
    before = torch.load(model_path, weights_only=True)["state_dict"]
    assert not torch.equal(state["mlp.weights.1"], before["mlp.weights.1"])
    # kill and resume gives the same rows
    resumed = kill_and_resume(safex, [*SAFE, "--safety-model", model_path], tmp_path / "killed")
    assert resumed == log


def test_run_labels_its_episodes_on_its_safety_models_scale(safex, hopper_demos, tmp_path):
    demos = tmp_path / "c250.h5"
    demos.write_bytes(hopper_demos.read_bytes())
    assert safex("label", demos, "--c", "250").code == 0
    pretrain_args = ["--epochs", "5", "--val-every", "5", "--val-episodes", "2", "--out", "m.pt"]
    assert safex("pretrain", demos, *pretrain_args).code == 0
    args = ["--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "3", "--safety"]
    assert safex("train", *args, "--safety-model", "m.pt", "--out", "run").code == 0
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    with np.load(tmp_path / "run" / state["buffer_file"]) as z:
        step, episode, safety, labelled = z["step"], z["episode"], z["safety"], z["labelled"]
    assert labelled.all()  # every episode of the run finished
    length = np.bincount(episode)[episode]
    torch.testing.assert_close(safety, safety_of_steps(step, length, c=250.0))
    assert not np.allclose(safety, safety_of_steps(step, length, c=500.0))


def test_c_defaults_to_the_environments_step_limit(safex, tmp_path):
    # not one of the paper's tasks: C is its own registered limit, 1000 steps
    assert safex("record-demos", "InvertedPendulum-v5", "-n", "2", "--out", "ip.h5").code == 0
    assert read_attrs("ip.h5")["safety_c"] == 1000.0
    assert safex("label", "ip.h5").code == 0
    assert read_attrs("ip.h5")["safety_c"] == 1000.0


def test_train_with_demos_pretrains_then_reuses(safex, demos):
    r = safex("train", *SAFE, "--demos", demos, "--out", "a")
    assert r.code == 0, r.err
    model = Path("data/models/hopper/safety.pt")
    assert model.is_file() and (Path("a") / "config.json").read_text().count(str(model)) == 1
    stamp = model.stat().st_mtime_ns
    assert safex("train", *SAFE, "--demos", demos, "--out", "b").code == 0
    assert model.stat().st_mtime_ns == stamp  # reused, not pretrained again
    assert Path("results").exists() is False  # --out was honoured


def test_bad_input(safex, demos, pretrained, tmp_path):
    one_sentence_error(safex("train", *SAFE, "--out", "x"), "--safety needs")
    assert not Path("x").exists()
    one_sentence_error(safex("train", *SAFE[:-1], "--demos", demos, "--out", "x"), "--safety")
    one_sentence_error(
        safex("train", *SAFE, "--task", "walker2d", "--demos", demos, "--out", "x"),
        "Hopper-v5",
        "Walker2d-v5",
    )
    one_sentence_error(
        safex(
            "train",
            *SAFE,
            "--task",
            "walker2d",
            "--safety-model",
            pretrained.model_path,
            "--out",
            "x",
        ),
        "Hopper-v5",
        "Walker2d-v5",
    )
    bad = tmp_path / "bad.pt"
    bad.write_bytes(pretrained.model_path.read_bytes()[:500])
    one_sentence_error(safex("train", *SAFE, "--safety-model", bad, "--out", "x"), str(bad))
    assert not Path("x").exists()
    one_sentence_error(safex("pretrain", demos, "--val-episodes", "40", "--out", "m.pt"), "too few")
    other = tmp_path / "walker.h5"
    assert safex("record-demos", "walker2d", "-n", "3", "--out", other).code == 0
    one_sentence_error(safex("pretrain", other, "--val-episodes", "10", "--out", "m.pt"), "too few")
    assert not Path("m.pt").exists()


def test_pretrain_cli(safex, demos):
    r = safex("pretrain", demos, "--epochs", "20", "--val-every", "5", "--val-episodes", "5")
    assert r.code == 0, r.err
    folder = Path("data/models/hopper")
    made = {p.name for p in folder.iterdir() if not p.name.startswith(".")}  # not its lock
    assert made == {"safety.pt", "pretrain.csv", "pretrain.png"}


SHARED = ["episode", "phase", "length", "return", "intrinsic_return", "terminated", "truncated"]


@pytest.mark.parametrize("algo", ["sac", "proto", "l2e"])
def test_a_safety_run_that_shapes_nothing_is_the_plain_run(safex, pretrained, algo):
    """Common random numbers: with alpha 0 the safety model changes no reward, and as it draws
    from its own streams only, the +safety run of a seed draws the plain run's numbers for all
    else: its episodes are the plain run's, row for row. With one generator for everything,
    loading the safety model alone (its initialisation) shifted every draw after it."""
    args = ["--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "6", "--algo", algo]
    assert safex("train", *args, "--out", "plain").code == 0
    safety = [*args, "--safety", "--safety-model", pretrained.model_path]
    r = safex("train", *safety, "--set", "shaping.alpha_start=0", "--out", "inert")
    assert r.code == 0, r.err
    plain, inert = pd.read_csv("plain/episodes.csv"), pd.read_csv("inert/episodes.csv")
    assert len(plain) == 12 and plain.env_steps.iloc[-1] > 64 + 100  # well past the warm-up
    pd.testing.assert_frame_equal(plain[[*SHARED, "env_steps"]], inert[[*SHARED, "env_steps"]])
    assert (inert.alpha == 0).all() and inert.mean_safety.notna().all()
    assert json.loads(Path("inert/config.json").read_text())["rng"] == "streams"
    # the shaping itself changes the run (so the equality above is not one of constants)
    assert safex("train", *safety, "--out", "shaped").code == 0
    shaped = pd.read_csv("shaped/episodes.csv")
    assert not shaped[SHARED].equals(plain[SHARED])


def test_a_run_of_the_older_single_generator_is_not_resumed(safex, tmp_path):
    args = ["--task", "hopper", "--profile", "smoke", "--out", "old"]
    assert safex("train", *args).code == 0
    (Path("old") / "done").unlink()
    config = json.loads(Path("old/config.json").read_text())
    del config["rng"]  # as an older safex wrote it
    Path("old/config.json").write_text(json.dumps(config))
    one_sentence_error(safex("train", *args, "--resume"), "older safex", "--force")
    assert safex("train", *args, "--force").code == 0


def test_clip_bounds_the_prediction_that_shapes_the_reward(safex, pretrained, demos):
    """shaping.clip: the prediction that scales the reward stays inside the pretraining
    labels' range (kept in the model); the model still learns from, and the statistics still
    see, its own prediction."""
    from safex_cli.buffer import Batch
    from safex_cli.safety.shaping import SafetyShaping

    model, saved = load_safety_model(pretrained.model_path)
    low, high = saved["label_range"]
    labels = np.concatenate([ep.safety for ep in read_demos(demos).episodes])
    assert low == 0 < high <= labels.max()  # the training split's: a final state's 0 included
    n = 256
    obs = torch.from_numpy(np.random.default_rng(0).normal(0, 3, (n, 11)).astype(np.float32))
    zeros = torch.zeros(n)
    batch = Batch(obs, torch.zeros(n, 3), torch.ones(n), obs, zeros, zeros, zeros)
    with torch.no_grad():
        pred = model(obs)
    assert (pred < low).any() and (pred > high).any()  # far from the demonstrations
    stats = torch.zeros(2)
    alpha = torch.tensor(0.5)
    frozen = SafetyShaping(FastSafetyLearner(model), alpha, False, stats, (low, high))
    torch.testing.assert_close(frozen(batch), 1 + 0.5 * pred.clamp(low, high))
    assert float(stats[1]) == pytest.approx(float(pred.sum()), rel=1e-5)  # unclipped
    # a run with it; a model without the range (an older safex's) is refused in one sentence
    args = ["train", "--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "3"]
    args += ["--safety", "--set", "shaping.clip=true"]
    assert safex(*args, "--safety-model", pretrained.model_path, "--out", "clip").code == 0
    del saved["label_range"]
    torch.save(saved, "old.pt")
    one_sentence_error(safex(*args, "--safety-model", "old.pt"), "old.pt", "pretrain it again")


def test_under_the_formula_reading_the_model_also_learns_the_states_that_ended_a_fall():
    """The learner's step on a batch takes the batch's states and, where a transition ended a
    terminated episode, its next state with the terminal label: one step on both, as one."""
    from safex_cli.buffer import Batch
    from safex_cli.safety.shaping import SafetyShaping

    torch.manual_seed(0)
    n = 64
    obs, nxt = torch.randn(n, 11), torch.randn(n, 11)
    terminated = (torch.arange(n) % 8 == 7).float()
    labelled = torch.ones(n)
    safety, final = torch.rand(n) * 0.2, -terminated * 0.9
    batch = Batch(obs, torch.zeros(n, 3), torch.ones(n), nxt, terminated, safety, labelled, final)

    def learner() -> FastSafetyLearner:  # the same weights each time (no deepcopy: the optimiser
        torch.manual_seed(1)  # steps flat buffers that a copy would not share)
        return FastSafetyLearner(FastSafetyModel(11))

    shaped, manual = learner(), learner()
    reward = SafetyShaping(shaped, torch.tensor(1.0), final_states=True)(batch)
    pred, _ = manual.step(
        torch.cat([obs, nxt]), torch.cat([safety, final]), torch.cat([labelled, terminated])
    )
    torch.testing.assert_close(reward, 1 + pred[:n])  # shaped by the batch's own states
    for a, b in zip(shaped.model.parameters(), manual.model.parameters(), strict=True):
        torch.testing.assert_close(a, b)
    plain, manual = learner(), learner()
    SafetyShaping(plain, torch.tensor(1.0))(batch)
    manual.step(obs, safety, labelled)
    for a, b in zip(plain.model.parameters(), manual.model.parameters(), strict=True):
        torch.testing.assert_close(a, b)  # the zero reading learns the batch's states alone


def test_a_run_reads_its_models_final_state_reading(safex, hopper_demos):
    demos = Path("formula.h5")
    demos.write_bytes(hopper_demos.read_bytes())
    assert safex("label", demos, "--terminal-label", "formula").code == 0
    pretrain = ["--epochs", "5", "--val-every", "5", "--val-episodes", "2", "--out", "f.pt"]
    assert safex("pretrain", demos, *pretrain).code == 0
    _, saved = load_safety_model(Path("f.pt"))
    assert saved["safety_terminal"] == "formula" and saved["label_range"][0] < -0.05
    args = ["train", "--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "4"]
    args += ["--safety", "--safety-model", "f.pt"]
    for k, extra in enumerate(([], ["shaping.learn=false"], ["shaping.clip=true"])):
        r = safex(*args, *(["--set", *extra] if extra else []), "--out", f"run{k}")
        assert r.code == 0, r.err
    one_sentence_error(
        safex(*args, "--set", "shaping.terminal_label=zero", "--out", "contradiction"),
        "contradicts f.pt",
        "--terminal-label zero",
    )


def test_a_run_on_the_reference_twins(safex, pretrained):
    """--set impl=reference: SAC and the safety model learning alongside run the autograd
    twins; the run is told apart in config.json and resumes only as it began."""
    args = ["train", "--task", "hopper", "--profile", "smoke", "--episodes-per-phase", "6"]
    args += ["--safety", "--safety-model", pretrained.model_path, "--checkpoint-every", "3"]
    assert safex(*args, "--set", "impl=reference", "--out", "ref").code == 0
    assert json.loads(Path("ref/config.json").read_text())["impl"] == "reference"
    assert safex(*args, "--out", "fast").code == 0
    ref, fast = pd.read_csv("ref/episodes.csv"), pd.read_csv("fast/episodes.csv")
    # the warm-up's random episodes are the same numbers; learning then differs in the last bits
    first = int((ref.env_steps <= 64).sum())
    pd.testing.assert_frame_equal(ref[SHARED][:first], fast[SHARED][:first])
    (Path("ref") / "done").unlink()
    one_sentence_error(
        safex(*args, "--set", "impl=auto", "--out", "ref", "--resume"), "impl=auto contradicts"
    )
    assert safex(*args, "--out", "ref", "--resume").code == 0  # as it began: its own config


@pytest.fixture(scope="module")
def humanoid_model(tmp_path_factory):
    """A model pretrained on 12 random Humanoid episodes, whose observation has dimensions that
    never move there (contact forces of bodies that touch nothing, the bodies' masses)."""
    from safex_cli.demonstrators import record_demos

    folder = tmp_path_factory.mktemp("humanoid")
    demos = record_demos("humanoid", episodes=12, seed=5, out=folder / "h.h5", progress=False)
    result = pretrain(
        demos, epochs=40, val_every=10, val_episodes=2, out=folder / "safety.pt", progress=False
    )
    return result, demos


def test_dimensions_constant_in_the_demonstrations_are_not_divided_by_a_vanishing_spread(
    humanoid_model,
):
    """An agent's state that moves where the demonstrations never did: the prediction stays
    within a small multiple of the labels' range (the unguarded spread, std + 1e-6, would
    multiply the move by a million)."""
    result, demos = humanoid_model
    model, meta = load_safety_model(result.model_path, "Humanoid-v5", 348)
    states = np.concatenate([ep.observations for ep in read_demos(demos).episodes])
    constant = np.flatnonzero(np.ptp(states, axis=0) == 0)
    assert result.constant_dims == len(meta["constant_dims"]) == len(constant) >= 24
    assert np.all(model.obs_std.numpy()[constant] == 1.0)
    lo, hi = meta["label_range"]
    x = torch.from_numpy(states.astype(np.float32))
    for move in (1.0, -1.0, 1e3):
        moved = x.clone()
        moved[:, constant] += move
        with torch.no_grad():
            pred = model(moved).numpy()
            old = model.mlp((moved - model.obs_mean) / (torch.from_numpy(
                states.astype(np.float32).std(0)) + 1e-6))[0][0, :, 0].numpy()  # fmt: skip
        outside = np.maximum(lo - pred, pred - hi).max()
        assert outside <= 3 * (hi - lo), (move, pred.min(), pred.max(), lo, hi)
        assert np.abs(old).max() > 100 * (hi - lo)  # what the guard prevents
    far = x.clone()
    far[:, 0] += 1e6  # a moving dimension pushed far beyond the demonstrations: clipped
    assert torch.equal(model.normalise(far)[:, 0], torch.full((len(x),), 10.0))


def test_the_guard_leaves_a_model_without_constant_dimensions_as_it_was(pretrained, demos):
    """Hopper's dimensions all move: the spread is the unguarded one, bit for bit, so runs on
    such tasks compute what they did (only an input beyond 10 spreads is clipped)."""
    from safex_cli.safety.model import input_spread

    model, meta = load_safety_model(pretrained.model_path, "Hopper-v5", 11)
    data = read_demos(demos)
    x_train = np.concatenate(
        [data.episodes[k].observations for k in meta["train_episodes"]]
    ).astype(np.float32)
    spread, constant = input_spread(x_train)
    assert not constant.any() and pretrained.constant_dims == 0
    assert np.array_equal(spread, x_train.std(0) + 1e-6)
    assert np.array_equal(model.obs_std.numpy(), spread)


def test_a_model_of_an_older_safex_is_refused_in_one_sentence(pretrained, tmp_path, safex):
    saved = torch.load(pretrained.model_path, weights_only=True)
    del saved["input_norm"]
    old = tmp_path / "old.pt"
    torch.save(saved, old)
    r = safex("train", "--task", "hopper", "--profile", "smoke", "--safety", "--safety-model", old)
    one_sentence_error(r, str(old), "older safex", "pretrain it again")


def test_the_sign_aware_form_raises_a_negative_reward_where_the_papers_lowers_it(safex):
    """shaping.form: the paper's r * (1 + alpha * s) and the sign-aware r + alpha * s * |r|
    agree for r >= 0; for r < 0 the paper's lowers a safe state's reward, the sign-aware raises
    it. A Hopper whose alive bonus is -5 pays negatively: its model's demonstrations and the
    run's first 10 episodes say so under the paper's form, nothing is said under the sign-aware
    one, and the report names the form each run used."""
    r, a, s = torch.tensor([2.0, -2.0]), torch.tensor(0.5), torch.tensor([1.0, 1.0])
    assert shape(r, a, s).tolist() == [3.0, -3.0]
    assert shape_sign_aware(r, a, s).tolist() == [3.0, -1.0]
    kw = ["--env-kwarg", "healthy_reward=-5"]
    assert safex("record-demos", "hopper", "-n", "12", *kw, "--out", "neg.h5").code == 0
    made = safex("pretrain", "neg.h5", "--epochs", "2", "--val-every", "1", "--val-episodes",
                 "2", "--out", "neg.pt")  # fmt: skip
    assert made.code == 0, made.err
    train = ["train", "--task", "hopper", "--safety", "--safety-model", "neg.pt", "--profile",
             "smoke", "--episodes-per-phase", "10", "--set", "phases=explore", "--set",
             "env_kwargs.healthy_reward=-5"]  # fmt: skip
    paper = safex(*train, "--out", "results/e/hopper/sac+safety/seed-0")
    assert paper.code == 0, paper.err
    text = " ".join(paper.err.split())
    assert text.startswith("SAC+Ours on hopper, seed 0, profile smoke:"), text
    assert "neg.h5: its rewards are negative on average" in text  # the model keeps it
    assert "the run's first 10 episodes returned -" in text
    assert text.count("lowers the reward of the states the model calls safe") == 2, text
    aware = safex(*train, "--set", "shaping.form=sign_aware", "--out",
                  "results/e/hopper/sac+safety/seed-1")  # fmt: skip
    assert aware.code == 0 and "lowers" not in aware.err, aware.err
    assert safex("report", "results/e", "--no-figures").code == 0
    said = " ".join(Path("results/e/report/report.md").read_text().split())
    assert "(the paper's form, shaping.form=paper) in 1 run;" in said, said
    assert "(the sign-aware form, shaping.form=sign_aware) in 1 run." in said, said
