"""Proposals and values of Sequential Monte Carlo planning (SMCP).

Piché, Thomas, Ibrahim, Bengio & Pal, *Probabilistic Planning with Sequential Monte
Carlo Methods*, ICLR 2019, https://arxiv.org/abs/1811.00353
(https://openreview.net/forum?id=ByetGn0cYX), sec. 3.2-3.4.

SMCP draws the next action of every particle from a **proposal** ``pi(a | s)`` (a
policy) and corrects with the weight update of eq. (3.3), which needs the proposal's
log-density and a **value** ``V(s)``, the log backward message
``log p(O_{t:T} | s_t)`` (eq. 3.2). Both are :class:`equinox.Module` s, so that their
parameters are pytree leaves: the SMC planner keeps them in its state, and a learned
policy or value network can replace them between calls without a retrace.

Interfaces (batched over particles, actions in normalised units ``[-1, 1]``):

* :class:`Proposal`: ``sample(key, states[N, nx], nominal[nu]) -> (actions[N, nu],
  log_prob[N])`` and ``log_prob(states[N, nx], actions[N, nu], nominal[nu]) -> [N]``.
  ``nominal`` is the previous MPC step's plan at the current depth (after the shift);
  proposals that do not use it (a policy network) ignore it.
* :class:`Value`: ``value(states[N, nx]) -> [N]``.

Shipped: :class:`GaussianProposal` (isotropic, the paper's toy proposal, sec. 4.1),
:class:`PlanProposal` (isotropic around the shifted previous plan),
:class:`UniformProposal`, :class:`MixtureProposal` (a defensive mixture of proposals),
:class:`TanhGaussianProposal` (a squashed Gaussian policy, SAC's, sec. 3.4),
:class:`ZeroValue` (``V = 0``, sec. 4.1) and :class:`FunctionValue`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.scipy.special import ndtr

from vimpc import noise as base_noise
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key


class Proposal(eqx.Module):
    """A batched policy ``pi(a | s)`` that SMC draws actions from (sec. 3.4)."""

    @property
    def uses_state(self) -> bool:
        """Whether ``sample`` depends on ``states`` beyond their number (default True).

        A proposal that returns False promises that its draws at one depth are a
        function of the key and the nominal only, so SMC may draw every depth's
        actions at once, before the particles are propagated.
        """
        return True

    def sample(self, key: Key, states: Array, nominal: Array) -> tuple[Array, Array]:
        """Draw one action per state.

        Args:
            key: randomness.
            states: ``[N, nx]`` particle states.
            nominal: ``[nu]`` the previous plan's action at this depth.

        Returns:
            ``(actions[N, nu], log_prob[N])``, log-density of each drawn action.
        """
        raise NotImplementedError

    def log_prob(self, states: Array, actions: Array, nominal: Array) -> Array:
        """Log-density ``[N]`` of ``actions[N, nu]`` given ``states[N, nx]``."""
        raise NotImplementedError


class Value(eqx.Module):
    """A batched soft value ``V(s) = log p(O_{t:T} | s_t)`` (eq. 3.2)."""

    def value(self, states: Array) -> Array:
        """``V`` of ``states[N, nx]``, shape ``[N]``."""
        raise NotImplementedError


class ZeroValue(Value):
    """``V = 0``: no backward message, the paper's toy setting (sec. 4.1)."""

    def value(self, states: Array) -> Array:
        """Zeros ``[N]``."""
        return jnp.zeros(states.shape[:1], states.dtype)


class FunctionValue(Value):
    """A value from a per-state function (e.g. a network), vmapped over particles.

    Attributes:
        fn: ``(state[nx]) -> []``; an :class:`equinox.Module` keeps its parameters as
            leaves of this pytree.
    """

    fn: Callable[[Array], Array]

    def value(self, states: Array) -> Array:
        """``fn`` of every state, shape ``[N]``."""
        return jax.vmap(self.fn)(states)


#: Largest last axis that :func:`_sum_last` adds up element by element.
_UNROLL_SUM = 8


def _sum_last(values: Array) -> Array:
    """``sum(values, axis=-1)``, written as element-wise adds for a short last axis.

    XLA CPU reduces a short minor axis (``nu = 2``) far slower than it adds the
    slices: 15x on ``[50, 1500, 2]`` (docs/speed.md).
    """
    size = values.shape[-1]
    if size > _UNROLL_SUM:
        return jnp.sum(values, axis=-1)
    total = values[..., 0]
    for i in range(1, size):
        total = total + values[..., i]
    return total


def _logsumexp_list(values: Sequence[Array]) -> Array:
    """``logsumexp`` over a short list of equal-shape arrays, element-wise.

    The same as ``jax.nn.logsumexp(jnp.stack(values), axis=0)`` (``-inf`` when
    every entry is ``-inf``), without a reduction over a short stacked axis.
    """
    if len(values) == 1:
        return values[0]
    top = functools.reduce(jnp.maximum, values)
    shift = jnp.where(jnp.isfinite(top), top, jnp.zeros_like(top))
    total = functools.reduce(jnp.add, [jnp.exp(v - shift) for v in values])
    return shift + jnp.log(total)


def _log_truncated_mass(mean: Array, std: Array) -> Array:
    """``log(Phi(b) - Phi(a))`` of the box ``[-1, 1]`` for ``N(mean, std^2)``."""
    lower = (CONTROL_LOW - mean) / std
    upper = (CONTROL_HIGH - mean) / std
    # Written so that neither tail underflows: use the tail that holds the smaller
    # mass.
    mass = jnp.where(
        lower > 0,
        ndtr(-lower) - ndtr(-upper),
        ndtr(upper) - ndtr(lower),
    )
    return jnp.log(jnp.maximum(mass, jnp.finfo(mean.dtype).tiny))


def _truncated_log_prob(actions: Array, mean: Array, std: Array) -> Array:
    """Log-density ``[N]`` of a diagonal normal truncated to ``[-1, 1]^nu``.

    ``mean`` is ``[nu]`` (shared by every row) or ``[N, nu]``: the normalising
    terms are computed at its shape, so a shared mean costs one ``ndtr`` per axis,
    not one per row.
    """
    z = (actions - jnp.broadcast_to(mean, actions.shape)) / std
    const = -jnp.log(std) - 0.5 * math.log(2 * math.pi) - _log_truncated_mass(mean, std)
    return _sum_last(-0.5 * z**2 + jnp.broadcast_to(const, actions.shape))


def _normal_log_prob(actions: Array, mean: Array, std: Array) -> Array:
    z = (actions - jnp.broadcast_to(mean, actions.shape)) / std
    return _sum_last(-0.5 * z**2 - jnp.log(std) - 0.5 * math.log(2 * math.pi))


def _gaussian_sample(
    key: Key, mean: Array, std: Array, num: int, truncate: bool, dtype
) -> tuple[Array, Array]:
    # The bounds and the truncated mass depend on the mean only: they are computed
    # at its shape ``[nu]`` and broadcast over the ``num`` rows.
    shape = (num, mean.shape[-1])
    rows = jnp.broadcast_to(mean, shape)
    if truncate:
        lower = (CONTROL_LOW - mean) / std
        upper = (CONTROL_HIGH - mean) / std
        z = base_noise.truncated_normal(key, lower, upper, shape, dtype)
        actions = jnp.clip(rows + std * z, CONTROL_LOW, CONTROL_HIGH)
        return actions, _truncated_log_prob(actions, mean, std)
    actions = rows + std * base_noise.normal(key, shape, dtype, generator="threefry")
    return actions, _normal_log_prob(actions, mean, std)


def _select_rows(pick: Array, values: Sequence[Array]) -> Array:
    """Row ``i`` of ``values[pick[i]]``: a chain of element-wise selects.

    ``values`` are ``[nu]`` (one per component, broadcast over the rows) or
    ``[N, nu]``; ``pick`` is ``[N]`` int. Selects, unlike a gather, stay
    vectorised on XLA CPU.
    """
    out = jnp.broadcast_to(values[0], pick.shape + values[0].shape[-1:])
    for k in range(1, len(values)):
        out = jnp.where((pick == k)[:, None], values[k], out)
    return out


def _gaussian_mixture_sample(
    key_pick: Key,
    key_draw: Key,
    log_mix: Array,
    params: Sequence[tuple[Array, Array]],
    num: int,
    truncate: bool,
    dtype,
) -> Array:
    """``num`` draws of a mixture of (truncated) normals, one draw per row.

    Each row picks component ``k`` with probability ``exp(log_mix[k])`` by
    inverting the mixture's CDF at one uniform, then draws from that component
    only. For truncated components the draw is the inverse-CDF draw of
    :func:`jax.random.truncated_normal` (``sqrt(2) erfinv(u)``, ``u`` uniform
    between the bounds' ``erf`` values), with those values computed per component
    and selected per row.

    Args:
        key_pick: randomness of the component choice.
        key_draw: randomness of the draw.
        log_mix: ``[K]`` normalised log mixture weights.
        params: ``K`` pairs ``(mean[nu], std[])``.
        num: N rows.
        truncate: truncate every component to the control box.
        dtype: float dtype.

    Returns:
        ``actions[N, nu]``, within the box when ``truncate``.
    """
    num_components = len(params)
    nu = params[0][0].shape[-1]
    u = base_noise.uniform(key_pick, (num,), dtype)
    cdf = jnp.cumsum(jnp.exp(log_mix.astype(dtype)))
    pick = jnp.zeros((num,), jnp.int32)
    for k in range(num_components - 1):
        pick = pick + (u >= cdf[k]).astype(jnp.int32)
    means = [jnp.broadcast_to(m, (nu,)).astype(dtype) for m, _ in params]
    stds = [jnp.broadcast_to(sd, (nu,)).astype(dtype) for _, sd in params]
    mean = _select_rows(pick, means)
    std = _select_rows(pick, stds)
    if not truncate:
        noise = base_noise.normal(key_draw, (num, nu), dtype, generator="threefry")
        return mean + std * noise
    sqrt2 = math.sqrt(2.0)
    lowers = [(CONTROL_LOW - m) / sd for m, sd in zip(means, stds, strict=True)]
    uppers = [(CONTROL_HIGH - m) / sd for m, sd in zip(means, stds, strict=True)]
    erf_low = _select_rows(pick, [jax.lax.erf(lo / sqrt2) for lo in lowers])
    erf_high = _select_rows(pick, [jax.lax.erf(hi / sqrt2) for hi in uppers])
    # Rounding must not push z out of the open interval (as jax.random ensures).
    inf = jnp.asarray(jnp.inf, dtype)
    lower = _select_rows(pick, [jnp.nextafter(lo, inf) for lo in lowers])
    upper = _select_rows(pick, [jnp.nextafter(hi, -inf) for hi in uppers])
    u = base_noise.uniform(key_draw, (num, nu), dtype, erf_low, erf_high)
    z = jnp.clip(sqrt2 * jax.lax.erf_inv(u), lower, upper)
    return jnp.clip(mean + std * z, CONTROL_LOW, CONTROL_HIGH)


class GaussianProposal(Proposal):
    """Isotropic normal ``N(mean, noise_std^2 I)``, the proposal of sec. 4.1.

    With ``truncate=True`` (default) it is truncated to the control box ``[-1, 1]^nu``
    and the log-density is the truncated one. This is a deliberate deviation from a
    plain Gaussian: controls are clipped before they are evaluated, and the weight
    correction ``-log pi`` of eq. (3.3) is only exact for the density of the action
    that is actually executed. ``truncate=False`` gives the plain Gaussian (raw
    samples, clipped by the problem, weighted by the unclipped density).

    Attributes:
        noise_std: ``[]`` float, standard deviation in normalised units (> 0).
        mean: ``[]`` or ``[nu]`` float, the centre.
        truncate: static, truncate to the control box.
    """

    noise_std: Array
    mean: Array
    truncate: bool = eqx.field(static=True, default=True)

    def __init__(
        self,
        noise_std: float | Array = 0.5,
        mean: float | Array = 0.0,
        *,
        truncate: bool = True,
    ):
        if isinstance(noise_std, int | float) and not noise_std > 0:
            raise ValueError(f"noise_std must be > 0, got {noise_std}")
        self.noise_std = jnp.asarray(noise_std, jnp.float32)
        self.mean = jnp.asarray(mean, jnp.float32)
        self.truncate = truncate

    @property
    def uses_state(self) -> bool:
        """False: the draws do not depend on the states."""
        return False

    def _mean(self, nominal: Array) -> Array:
        return jnp.broadcast_to(self.mean, nominal.shape).astype(nominal.dtype)

    def gaussian_params(self, nominal: Array) -> tuple[Array, Array]:
        """``(mean[nu], std[])`` of the (untruncated) normal, in ``nominal``'s dtype."""
        return self._mean(nominal), self.noise_std.astype(nominal.dtype)

    def sample(self, key: Key, states: Array, nominal: Array) -> tuple[Array, Array]:
        """Draw ``[N, nu]`` actions around ``mean``; ``states`` only give N."""
        std = self.noise_std.astype(nominal.dtype)
        return _gaussian_sample(
            key, self._mean(nominal), std, states.shape[0], self.truncate, nominal.dtype
        )

    def log_prob(self, states: Array, actions: Array, nominal: Array) -> Array:
        """Log-density ``[N]`` of ``actions``."""
        del states
        std = self.noise_std.astype(actions.dtype)
        fn = _truncated_log_prob if self.truncate else _normal_log_prob
        return fn(actions, self._mean(nominal), std)


class PlanProposal(Proposal):
    """Isotropic normal around the shifted previous plan, ``N(nominal, noise_std^2 I)``.

    The SMC planner passes the previous MPC step's drawn sequence (shifted by the
    controller) as ``nominal``, one action per depth, so that the particles start
    from the last plan and the planner is useful in closed loop without learning.
    Truncated to the control box like :class:`GaussianProposal`.

    Attributes:
        noise_std: ``[]`` float, standard deviation in normalised units (> 0).
        truncate: static, truncate to the control box.
    """

    noise_std: Array
    truncate: bool = eqx.field(static=True, default=True)

    def __init__(self, noise_std: float | Array = 0.5, *, truncate: bool = True):
        if isinstance(noise_std, int | float) and not noise_std > 0:
            raise ValueError(f"noise_std must be > 0, got {noise_std}")
        self.noise_std = jnp.asarray(noise_std, jnp.float32)
        self.truncate = truncate

    @property
    def uses_state(self) -> bool:
        """False: the draws do not depend on the states."""
        return False

    def gaussian_params(self, nominal: Array) -> tuple[Array, Array]:
        """``(mean[nu], std[])`` of the (untruncated) normal, in ``nominal``'s dtype."""
        mean = jnp.clip(nominal, CONTROL_LOW, CONTROL_HIGH)
        return mean, self.noise_std.astype(nominal.dtype)

    def sample(self, key: Key, states: Array, nominal: Array) -> tuple[Array, Array]:
        """Draw ``[N, nu]`` actions around ``nominal``."""
        std = self.noise_std.astype(nominal.dtype)
        mean = jnp.clip(nominal, CONTROL_LOW, CONTROL_HIGH)
        return _gaussian_sample(
            key, mean, std, states.shape[0], self.truncate, nominal.dtype
        )

    def log_prob(self, states: Array, actions: Array, nominal: Array) -> Array:
        """Log-density ``[N]`` of ``actions``."""
        del states
        std = self.noise_std.astype(actions.dtype)
        mean = jnp.clip(nominal, CONTROL_LOW, CONTROL_HIGH)
        fn = _truncated_log_prob if self.truncate else _normal_log_prob
        return fn(actions, mean, std)


class UniformProposal(Proposal):
    """Uniform on the control box ``[-1, 1]^nu`` (log-density ``-nu log 2``)."""

    @property
    def uses_state(self) -> bool:
        """False: the draws do not depend on the states."""
        return False

    def sample(self, key: Key, states: Array, nominal: Array) -> tuple[Array, Array]:
        """Draw ``[N, nu]`` uniform actions."""
        shape = (states.shape[0],) + nominal.shape
        actions = jax.random.uniform(
            key, shape, nominal.dtype, minval=CONTROL_LOW, maxval=CONTROL_HIGH
        )
        return actions, self.log_prob(states, actions, nominal)

    def log_prob(self, states: Array, actions: Array, nominal: Array) -> Array:
        """``-nu log(2)`` inside the box, ``-inf`` outside."""
        del states, nominal
        inside = jnp.all((actions >= CONTROL_LOW) & (actions <= CONTROL_HIGH), axis=-1)
        log_density = -actions.shape[-1] * math.log(CONTROL_HIGH - CONTROL_LOW)
        return jnp.where(inside, jnp.asarray(log_density, actions.dtype), -jnp.inf)


class MixtureProposal(Proposal):
    """A mixture ``sum_k c_k pi_k(a | s)`` of proposals (defensive importance sampling).

    Each particle picks a component with probability ``c_k``; its log-density is that
    of the whole mixture, so the weights of eq. (3.3) stay exact. Mixing the previous
    plan with a broad proposal keeps a share of particles exploring.

    Attributes:
        components: the proposals.
        log_mix: ``[K]`` normalised log mixture weights.
    """

    components: tuple[Proposal, ...]
    log_mix: Array

    def __init__(
        self,
        components: Sequence[Proposal],
        weights: Sequence[float] | Array | None = None,
    ):
        components = tuple(components)
        if not components:
            raise ValueError("MixtureProposal needs at least one component, got none")
        if weights is None:
            weights = [1.0] * len(components)
        weights = jnp.asarray(weights, jnp.float32)
        if weights.shape != (len(components),):
            raise ValueError(
                f"weights must have shape [{len(components)}], got shape "
                f"{tuple(weights.shape)}"
            )
        if not isinstance(weights, jax.core.Tracer) and not bool(
            jnp.all(weights >= 0) & (jnp.sum(weights) > 0)
        ):
            raise ValueError(
                f"weights must be >= 0 with a positive sum, got {weights.tolist()}"
            )
        self.components = components
        with jax.numpy_dtype_promotion("standard"):
            self.log_mix = jnp.log(weights / jnp.sum(weights))

    @property
    def uses_state(self) -> bool:
        """Whether any component's draws depend on the states."""
        return any(c.uses_state for c in self.components)

    def _gaussian_family(self) -> bool:
        """Whether every component is a normal of one kind (truncated or not)."""
        kinds = {
            getattr(c, "truncate", None) if hasattr(c, "gaussian_params") else None
            for c in self.components
        }
        return len(kinds) == 1 and None not in kinds

    def sample(self, key: Key, states: Array, nominal: Array) -> tuple[Array, Array]:
        """Draw a component per particle, then its action.

        When every component is a :class:`GaussianProposal` or
        :class:`PlanProposal` of one kind, each particle draws from its own
        component only (:func:`_gaussian_mixture_sample`); otherwise every
        component draws for every particle and each particle keeps its
        component's draw.
        """
        key_pick, key_draw = jax.random.split(key)
        num = states.shape[0]
        if self._gaussian_family():
            params = [c.gaussian_params(nominal) for c in self.components]
            actions = _gaussian_mixture_sample(
                key_pick,
                key_draw,
                self.log_mix,
                params,
                num,
                self.components[0].truncate,
                nominal.dtype,
            )
            return actions, self.log_prob(states, actions, nominal)
        keys = jax.random.split(key_draw, len(self.components))
        draws = jnp.stack(
            [
                c.sample(k, states, nominal)[0]
                for c, k in zip(self.components, keys, strict=True)
            ]
        )  # [K, N, nu]
        pick = jax.random.categorical(
            key_pick, self.log_mix.astype(nominal.dtype), shape=(num,)
        )
        actions = jnp.take_along_axis(draws, pick[None, :, None], axis=0)[0]
        return actions, self.log_prob(states, actions, nominal)

    def log_prob(self, states: Array, actions: Array, nominal: Array) -> Array:
        """``logsumexp_k (log c_k + log pi_k(a | s))``."""
        log_mix = self.log_mix.astype(actions.dtype)
        return _logsumexp_list(
            [
                c.log_prob(states, actions, nominal) + log_mix[k]
                for k, c in enumerate(self.components)
            ]
        )


def _log_one_minus_tanh_sq(pre_tanh: Array) -> Array:
    # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2 u)) (the form of OpenAI Spinning
    # Up's SAC and TFP's tanh bijector): finite where tanh(u) rounds to +-1 in
    # float32 (|u| > 9), unlike log(1 - a^2).
    return 2.0 * (math.log(2.0) - pre_tanh - jax.nn.softplus(-2.0 * pre_tanh))


def tanh_gaussian_log_prob(pre_tanh: Array, mean: Array, log_std: Array) -> Array:
    """Log-density of ``a = tanh(u)``, ``u ~ N(mean, exp(log_std)^2)`` diagonal.

    The change of variables (Haarnoja et al. 2018, https://arxiv.org/abs/1801.01290,
    app. C): ``log pi(a) = log N(u) - sum_d log(1 - tanh(u_d)^2)``, evaluated
    at the pre-squash sample ``u`` so that it stays finite at the box edges.

    Args:
        pre_tanh: ``[..., nu]`` the Gaussian sample ``u``.
        mean: ``[..., nu]`` the Gaussian mean.
        log_std: ``[..., nu]`` its log standard deviation.

    Returns:
        ``[...]`` the log-density of ``tanh(u)`` on ``(-1, 1)^nu``.
    """
    z = (pre_tanh - mean) * jnp.exp(-log_std)
    per_axis = -0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi)
    return jnp.sum(per_axis - _log_one_minus_tanh_sq(pre_tanh), axis=-1)


def tanh_gaussian_sample(
    key: Key, mean: Array, log_std: Array
) -> tuple[Array, Array, Array]:
    """Reparameterised draw ``a = tanh(mean + std * eps)`` with its log-density.

    Args:
        key: randomness of ``eps ~ N(0, I)``.
        mean: ``[..., nu]`` Gaussian mean.
        log_std: ``[..., nu]`` Gaussian log standard deviation.

    Returns:
        ``(actions[..., nu], log_prob[...], pre_tanh[..., nu])``.
    """
    eps = jax.random.normal(key, mean.shape, mean.dtype)
    pre_tanh = mean + jnp.exp(log_std) * eps
    return jnp.tanh(pre_tanh), tanh_gaussian_log_prob(pre_tanh, mean, log_std), pre_tanh


#: ``atanh`` is taken of actions clipped this far inside the box (float32 rounding).
_ATANH_MARGIN = 1e-6


class TanhGaussianProposal(Proposal):
    """A squashed Gaussian policy ``a = tanh(u)``, ``u ~ N(mu(s), sigma(s)^2)``.

    The proposal of SMCP with SAC (sec. 3.4): ``policy`` maps one state to the mean
    and log standard deviation of ``u``; its log-density is that of the squashed
    action (:func:`tanh_gaussian_log_prob`), so the ``-log pi`` of eq. (3.3) is the
    density of the action that is executed. The nominal is ignored.

    Attributes:
        policy: ``(state[nx]) -> (mean[nu], log_std[nu])``; an
            :class:`equinox.Module` keeps its parameters as leaves of this pytree.
    """

    policy: Callable[[Array], tuple[Array, Array]]

    def sample(self, key: Key, states: Array, nominal: Array) -> tuple[Array, Array]:
        """Draw one squashed action per state: ``(actions[N, nu], log_prob[N])``."""
        mean, log_std = jax.vmap(self.policy)(states)
        actions, log_prob, _ = tanh_gaussian_sample(
            key, mean.astype(nominal.dtype), log_std.astype(nominal.dtype)
        )
        return actions, log_prob

    def log_prob(self, states: Array, actions: Array, nominal: Array) -> Array:
        """Log-density ``[N]`` of ``actions`` (clipped just inside the box)."""
        del nominal
        mean, log_std = jax.vmap(self.policy)(states)
        bound = CONTROL_HIGH - _ATANH_MARGIN
        pre_tanh = jnp.arctanh(jnp.clip(actions, -bound, bound))
        return tanh_gaussian_log_prob(
            pre_tanh, mean.astype(actions.dtype), log_std.astype(actions.dtype)
        )


__all__ = [
    "FunctionValue",
    "GaussianProposal",
    "MixtureProposal",
    "PlanProposal",
    "Proposal",
    "TanhGaussianProposal",
    "UniformProposal",
    "Value",
    "ZeroValue",
    "tanh_gaussian_log_prob",
    "tanh_gaussian_sample",
]
