"""Dynamics models: analytic JAX dynamics, learned ensembles, simulator backends."""

from vimpc.models.analytic import AnalyticModel

__all__ = ["AnalyticModel"]
