"""The variance-exploding SDE of Score-PA: dQ = sigma^t dw on t in [0, 1] (paper §3.3)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class VESDE:
    """dQ = sigma^t dw. Marginal p_0t(Q_t | Q_0) = N(Q_0, sigma_t^2 I)."""

    sigma: float = 25.0  # paper §3.3 and appendix: sigma = 25
    T: float = 1.0

    def marginal_std(self, t: torch.Tensor) -> torch.Tensor:
        """sigma_t = sqrt((sigma^(2t) - 1) / (2 ln sigma)) for t of any shape."""
        return torch.sqrt((self.sigma ** (2.0 * t) - 1.0) / (2.0 * math.log(self.sigma)))

    def time_of_std(self, std: torch.Tensor) -> torch.Tensor:
        """The inverse of marginal_std: t = ln(1 + 2 ln(sigma) std^2) / (2 ln sigma)."""
        two_log = 2.0 * math.log(self.sigma)
        return torch.log1p(two_log * std**2) / two_log

    def diffusion(self, t: torch.Tensor) -> torch.Tensor:
        """g(t) = sigma^t."""
        return self.sigma**t

    def loss_weight(self, t: torch.Tensor) -> torch.Tensor:
        """lambda(t) = sigma_t^2, the paper's weighting."""
        return self.marginal_std(t) ** 2

    def prior_std(self) -> float:
        """Standard deviation of the prior N(0, sigma_1^2 I)."""
        return math.sqrt((self.sigma ** (2.0 * self.T) - 1.0) / (2.0 * math.log(self.sigma)))

    def prior_sampling(self, shape: tuple[int, ...], generator: torch.Generator | None = None) -> torch.Tensor:
        """Draw Q_T ~ N(0, sigma_1^2 I) of the given shape (float32)."""
        return torch.randn(shape, generator=generator) * self.prior_std()

    def perturb(
        self, q0: torch.Tensor, t: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample Q_t ~ p_0t(. | Q_0).

        q0: (B, ..., D) clean poses; t: (B,) times. Returns (q_t, z, std) with z the unit noise
        and std (B, 1, ..., 1) broadcastable to q0.
        """
        std = self.marginal_std(t).reshape((-1,) + (1,) * (q0.dim() - 1))
        z = torch.randn(q0.shape, generator=generator, dtype=q0.dtype, device=q0.device)
        return q0 + std * z, z, std
