"""Variational families over control sequences: Gaussian, Gaussian mixture, uniform."""

from vimpc.distributions.base import Distribution
from vimpc.distributions.gaussian import GaussianParams, gaussian
from vimpc.distributions.mixture import MixtureParams, em_step, mixture
from vimpc.distributions.uniform import uniform

__all__ = [
    "Distribution",
    "GaussianParams",
    "MixtureParams",
    "em_step",
    "gaussian",
    "mixture",
    "uniform",
]
