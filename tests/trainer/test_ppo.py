"""GAE, per-critic advantage normalisation (hand-made numbers), PPO plumbing."""

import torch

from trainer.storage import RolloutStorage, combined_advantage, compute_gae, normalize


def test_gae_hand_made():
    # T=3, N=1; gamma=0.5, lam=0.5; episode ends at t=1
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [2.0]])
    d = torch.tensor([[0.0], [1.0], [0.0]])
    last = torch.tensor([4.0])
    ret, adv = compute_gae(r, v, d, last, gamma=0.5, lam=0.5)
    # t=2: delta = 3 + 0.5*4 - 2 = 3 ; adv = 3
    # t=1: terminal: delta = 2 - 1 = 1 ; adv = 1
    # t=0: delta = 1 + 0.5*1 - 0.5 = 1 ; adv = 1 + 0.25*1 = 1.25
    torch.testing.assert_close(adv, torch.tensor([[1.25], [1.0], [3.0]]))
    torch.testing.assert_close(ret, adv + v)


def test_gae_lambda_one_is_discounted_return_minus_value():
    r = torch.tensor([[1.0], [1.0]])
    v = torch.zeros(2, 1)
    ret, _ = compute_gae(r, v, torch.zeros(2, 1), torch.tensor([10.0]), gamma=0.9, lam=1.0)
    torch.testing.assert_close(ret[:, 0], torch.tensor([1 + 0.9 + 0.81 * 10, 1 + 0.9 * 10]))


def test_each_critic_normalised_then_summed_equally():
    a = torch.tensor([1.0, 2.0, 3.0, 4.0])
    b = torch.tensor([-1000.0, 0.0, 0.0, 1000.0])  # a sharp barrier critic must not dominate
    combo = combined_advantage({"barrier": b, "standard": a})
    na = (a - 2.5) / a.std()
    nb = b / b.std()
    torch.testing.assert_close(combo, na + nb)
    torch.testing.assert_close(normalize(b * 1e3), normalize(b))
    assert abs(float(combo.mean())) < 1e-6


def test_storage_minibatches_cover_batch():
    s = RolloutStorage(4, 3, 5, 2, 12, ("barrier", "standard"))
    for t in range(4):
        s.add(torch.randn(3, 5), torch.randn(3, 2), torch.randn(3, 12), torch.zeros(3), torch.zeros(3, 12),
              torch.ones(3, 12), {"barrier": torch.zeros(3), "standard": torch.zeros(3)},
              {"barrier": torch.randn(3), "standard": torch.randn(3)}, torch.zeros(3))
    s.compute_returns({"barrier": torch.zeros(3), "standard": torch.zeros(3)}, 0.99, 0.95)
    mbs = list(s.minibatches(2, 1))
    assert len(mbs) == 2 and mbs[0]["obs"].shape == (6, 5) and mbs[0]["advantage"].shape == (6,)
