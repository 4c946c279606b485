import numpy as np
import torch

from safex_cli.buffer import ReplayBuffer
from safex_cli.safety.labels import safety_labels


def _fill(buf: ReplayBuffer, lengths: list[int], finish_last: bool = True) -> None:
    for k, n in enumerate(lengths):
        for i in range(n):
            buf.add(np.full(2, 100 * k + i), np.zeros(1), float(i), np.zeros(2), i == n - 1)
        if finish_last or k < len(lengths) - 1:
            buf.finish_episode()


def test_episode_bookkeeping_and_labels():
    buf = ReplayBuffer(100, 2, 1)
    _fill(buf, [3, 5, 4], finish_last=False)
    d = buf.data
    np.testing.assert_array_equal(d["episode"][:12].numpy(), [0] * 3 + [1] * 5 + [2] * 4)
    np.testing.assert_array_equal(d["step"][:12].numpy(), [0, 1, 2, 0, 1, 2, 3, 4, 0, 1, 2, 3])
    # finished episodes are labelled with the formula, the running one is not
    np.testing.assert_allclose(d["safety"][3:8].numpy(), safety_labels(5)[:5])
    assert d["labelled"][:8].sum() == 8 and d["labelled"][8:12].sum() == 0
    assert buf.finish_episode() == 4
    np.testing.assert_allclose(d["safety"][8:12].numpy(), safety_labels(4)[:4])


def test_ring_wraps_and_labels_the_kept_part():
    buf = ReplayBuffer(6, 2, 1)
    _fill(buf, [4, 5])
    assert len(buf) == 6 and buf.pos == 3
    # the second episode sits in slots 4, 5, 0, 1, 2
    np.testing.assert_array_equal(buf.data["episode"].numpy(), [1, 1, 1, 0, 1, 1])
    np.testing.assert_allclose(buf.data["safety"][[4, 5, 0, 1, 2]].numpy(), safety_labels(5)[:5])


def test_sampling_is_seeded_and_in_range():
    a, b = ReplayBuffer(50, 2, 1, seed=4), ReplayBuffer(50, 2, 1, seed=4)
    _fill(a, [10, 10])
    _fill(b, [10, 10])
    x, y = a.sample(64), b.sample(64)
    assert torch.equal(x.obs, y.obs)
    assert set(x.obs[:, 0].tolist()) <= {100 * k + i for k in range(2) for i in range(10)}


def test_state_dict_round_trip(tmp_path):
    a = ReplayBuffer(50, 2, 1, seed=1)
    _fill(a, [7, 3], finish_last=False)
    a.save_data(tmp_path / "b.npz")
    b = ReplayBuffer(50, 2, 1, seed=99)
    b.load_state_dict(a.state_dict())
    b.load_data(tmp_path / "b.npz")
    for k in a.data:
        assert torch.equal(a.data[k], b.data[k])
    assert torch.equal(a.sample(16).obs, b.sample(16).obs)
    assert b.finish_episode() == a.finish_episode() == 3


def test_the_formula_reading_labels_the_state_that_ended_a_terminated_episode():
    from safex_cli.safety.labels import terminal_label

    buf = ReplayBuffer(100, 2, 1, terminal="formula")
    _fill(buf, [3, 5])  # each episode terminates at its last transition
    for i in range(4):  # a third that is cut off (truncated): its last next_obs is no fall
        buf.add(np.full(2, 200 + i), np.zeros(1), 0.0, np.zeros(2), False)
    buf.finish_episode()
    np.testing.assert_allclose(
        buf.data["next_safety"][:12].numpy(),
        [0, 0, terminal_label(3), 0, 0, 0, 0, terminal_label(5), 0, 0, 0, 0],
    )
    batch = buf.batch_at(torch.arange(12))
    torch.testing.assert_close(batch.next_safety, buf.data["next_safety"][:12])
    zero = ReplayBuffer(10, 2, 1)
    _fill(zero, [3])
    assert zero.sample(4).next_safety is None  # the zero reading keeps none
