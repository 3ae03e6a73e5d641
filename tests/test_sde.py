"""The VE SDE: sigma_t, g(t), prior and the perturbation kernel."""

import math

import torch

from scorepa_viz.sde import VESDE


def test_marginal_std_matches_the_paper_formula():
    sde = VESDE(sigma=25.0)
    t = torch.tensor([1e-5, 0.1, 0.5, 1.0], dtype=torch.float64)
    expected = torch.sqrt((25.0 ** (2 * t) - 1) / (2 * math.log(25.0)))
    assert torch.allclose(sde.marginal_std(t), expected)
    assert math.isclose(sde.prior_std(), float(expected[-1]))


def test_diffusion_is_sigma_to_the_t_and_its_square_integrates_to_the_variance():
    sde = VESDE()
    t = torch.linspace(0, 0.8, 20001, dtype=torch.float64)
    g2 = sde.diffusion(t) ** 2
    integral = torch.trapezoid(g2, t)
    assert torch.isclose(integral, sde.marginal_std(torch.tensor(0.8, dtype=torch.float64)) ** 2, rtol=1e-6)


def test_loss_weight_is_marginal_variance():
    sde = VESDE()
    t = torch.rand(10)
    assert torch.allclose(sde.loss_weight(t), sde.marginal_std(t) ** 2)


def test_perturbation_has_the_marginal_std():
    sde = VESDE()
    q0 = torch.zeros(20000, 3, 6)
    t = torch.full((20000,), 0.5)
    q, z, std = sde.perturb(q0, t, torch.Generator().manual_seed(0))
    assert torch.allclose(q, std * z)
    assert abs(float(q.std()) / float(sde.marginal_std(torch.tensor(0.5))) - 1) < 0.01


def test_time_of_std_inverts_marginal_std():
    sde = VESDE()
    t = torch.tensor([1e-5, 1e-3, 0.05, 0.5, 1.0], dtype=torch.float64)
    assert torch.allclose(sde.time_of_std(sde.marginal_std(t)), t, rtol=1e-9, atol=1e-12)
