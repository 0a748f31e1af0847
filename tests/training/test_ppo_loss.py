"""The clipped surrogate for a cost: the pessimistic bound is max(r*A, clip(r)*A), not the published min."""
import torch

from training.ppo import cost_surrogate_loss, normalise, published_surrogate_loss

CLIP = 0.2


def _loss_and_grad(fn, ratio, advantage):
    r = torch.tensor(ratio, dtype=torch.float64, requires_grad=True)
    loss = fn(r, torch.tensor(advantage, dtype=torch.float64), CLIP)
    loss.backward()
    return loss.item(), r.grad.tolist()


def test_correct_bound_stops_outside_the_trust_region_where_published_min_does_not():
    # path 0 cost more than expected (A > 0) and its probability already fell to r = 0.5;
    # path 1 cost less (A < 0) and its probability already rose to r = 1.5.
    ratio, advantage = [0.5, 1.5], [1.0, -1.0]
    loss, grad = _loss_and_grad(cost_surrogate_loss, ratio, advantage)
    # max(0.5, 0.8) = 0.8 and max(-1.5, -1.2) = -1.2: both clipped, so no further push.
    assert abs(loss - (0.8 - 1.2) / 2) < 1e-12
    assert grad == [0.0, 0.0]
    loss, grad = _loss_and_grad(published_surrogate_loss, ratio, advantage)
    # min(0.5, 0.8) = 0.5 and min(-1.5, -1.2) = -1.5: unclipped, gradient descent keeps going.
    assert abs(loss - (0.5 - 1.5) / 2) < 1e-12
    assert grad == [0.5, -0.5]


def test_correct_bound_corrects_an_overshoot_that_published_min_ignores():
    # a costly path (A > 0) whose probability rose to r = 1.5: the correct loss pulls it back down.
    loss, grad = _loss_and_grad(cost_surrogate_loss, [1.5], [1.0])
    assert abs(loss - 1.5) < 1e-12 and grad == [1.0]
    loss, grad = _loss_and_grad(published_surrogate_loss, [1.5], [1.0])
    assert abs(loss - 1.2) < 1e-12 and grad == [0.0]


def test_cost_bound_is_reward_ppo_with_reward_minus_cost():
    gen = torch.Generator().manual_seed(3)
    ratio = torch.rand(1000, generator=gen, dtype=torch.float64) * 2.0
    adv = torch.randn(1000, generator=gen, dtype=torch.float64)
    reward_adv = -adv
    reward_objective = torch.minimum(ratio * reward_adv, ratio.clamp(1 - CLIP, 1 + CLIP) * reward_adv).mean()
    assert torch.allclose(cost_surrogate_loss(ratio, adv, CLIP), -reward_objective, atol=1e-12)


def test_both_agree_inside_the_clip_range():
    ratio, adv = [0.9, 1.1, 1.0], [1.0, -2.0, 0.5]
    assert abs(_loss_and_grad(cost_surrogate_loss, ratio, adv)[0]
               - _loss_and_grad(published_surrogate_loss, ratio, adv)[0]) < 1e-12


def test_normalise_is_per_actor():
    gen = torch.Generator().manual_seed(0)
    a = torch.randn(10, 5, 2, generator=gen) * torch.tensor([1.0, 10.0, 100.0, 0.1, 5.0]).view(1, 5, 1) + 7.0
    n = normalise(a)
    flat = n.transpose(0, 1).reshape(5, -1)
    assert torch.allclose(flat.mean(dim=1), torch.zeros(5), atol=1e-5)
    assert torch.allclose(flat.std(dim=1), torch.ones(5), atol=1e-4)
