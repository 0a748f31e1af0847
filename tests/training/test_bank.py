"""The batched five-actor model computes exactly what five separate Actor modules compute."""
import pytest
import torch

from training.bank import ActorBank, CriticBank
from training.networks import Actor, Critic


def _random_grids(n, seed, p=0.3):
    gen = torch.Generator().manual_seed(seed)
    return (torch.rand(n, 1, 5, 5, generator=gen) > p).float()


@pytest.mark.parametrize("variant,layers,parameters", [
    ("paper", 2, 381),  # the published actor: 20*9+20 + 20*9+1
    ("linear", 2, 381),
    ("linear", 3, 381 + 20 * 20 * 9 + 20),
    ("paper", 4, 381 + 2 * (20 * 20 * 9 + 20)),
])
def test_bank_equals_five_actors(variant, layers, parameters):
    bank = ActorBank(variant, 20, 5, torch.Generator().manual_seed(11), layers)
    actors = bank.to_actors()
    assert len(actors) == 5 and all(isinstance(a, Actor) for a in actors)
    assert all(a.layers == layers for a in actors)
    assert sum(p.numel() for p in actors[0].parameters()) == parameters
    x = _random_grids(257, 1)
    separate = torch.stack([a(x) for a in actors], dim=1)
    with torch.no_grad():
        assert torch.allclose(bank(x), separate, atol=1e-6, rtol=0)
        assert torch.allclose(bank.logits(x), torch.stack([a.logits(x) for a in actors], dim=1), atol=1e-6, rtol=0)


@pytest.mark.parametrize("layers", [2, 3])
def test_from_actors_round_trip_with_independent_modules(layers):
    torch.manual_seed(5)  # nn.Conv2d's default init draws from the global generator
    actors = [Actor("linear", 20, layers).eval() for _ in range(5)]
    bank = ActorBank.from_actors(actors)
    x = _random_grids(64, 2)
    with torch.no_grad():
        assert torch.allclose(bank(x), torch.stack([a(x) for a in actors], dim=1), atol=1e-6, rtol=0)
    for mine, theirs in zip(bank.to_actors(), actors):
        for (name, p), q in zip(mine.state_dict().items(), theirs.state_dict().values()):
            assert torch.equal(p, q), name


def test_critic_bank_equals_five_critics():
    bank = CriticBank(10, 128, 5, torch.Generator().manual_seed(4))
    x = _random_grids(100, 3)
    with torch.no_grad():
        values = bank(x)
        for k in range(5):
            critic = Critic(10, 128)
            critic.conv1.weight.copy_(bank.w1[10 * k:10 * (k + 1)])
            critic.conv1.bias.copy_(bank.b1[10 * k:10 * (k + 1)])
            critic.conv2.weight.copy_(bank.w2[k:k + 1])
            critic.conv2.bias.copy_(bank.b2[k:k + 1])
            for layer, w, b in zip([0, 2, 4, 6], bank.weights, bank.biases):
                critic.mlp[layer].weight.copy_(w[k].T)
                critic.mlp[layer].bias.copy_(b[k, 0])
            assert torch.allclose(values[:, k], critic(x), atol=1e-5, rtol=1e-6)


def test_gradients_stay_per_actor():
    bank = ActorBank("linear", 20, 5, torch.Generator().manual_seed(0), layers=3)
    x = _random_grids(8, 0)
    bank.logits(x)[:, 2].sum().backward()  # only actor 2's output
    c = bank.channels
    for k in range(5):
        for grad in (bank.w1.grad, bank.hidden_w[0].grad):
            touched = grad[k * c:(k + 1) * c].abs().sum().item() > 0
            assert touched == (k == 2)


def test_two_layer_bank_draws_the_published_weights():
    """Adding hidden layers changed no draw of the two-layer bank (the paper preset reproduces)."""
    gen = torch.Generator().manual_seed(3)
    bank = ActorBank("paper", 20, 5, gen)
    gen = torch.Generator().manual_seed(3)
    draws = [torch.rand(shape, generator=gen) * 2.0 - 1.0 for shape in ((100, 1, 3, 3), (100,), (5, 20, 3, 3))]
    assert torch.allclose(bank.w1, draws[0] / 3.0, atol=1e-7)  # U(-1/sqrt(fan_in), 1/sqrt(fan_in))
    assert torch.allclose(bank.w2, draws[2] / 180 ** 0.5, atol=1e-7)  # the last layer follows b1
