"""Sequential Monte Carlo planning (SMCP): SIR (alg. 1) and SIS (alg. 2).

Piché, Thomas, Ibrahim, Bengio & Pal, *Probabilistic Planning with Sequential Monte
Carlo Methods*, ICLR 2019, https://arxiv.org/abs/1811.00353
(https://openreview.net/forum?id=ByetGn0cYX), sec. 2.2, 3.3-3.4, app. A.4, A.6, A.8.

N particles start at the current state. At every depth ``t`` each particle draws
``a_t ~ pi(. | s_t)`` from a proposal, the problem's step model gives ``(s_{t+1},
cost_t)`` with reward ``r_t = -cost_t``, and its log-weight grows by the advantage of
eq. (3.3),

    A = r_t / temperature - log pi(a_t | s_t) + V(s_{t+1}) - log E[exp V(s_t)],

where, as in the paper (sec. 3.4), the expectation is estimated with the one sample
at hand, ``log E[exp V(s_t)] ~ V(s_t)``. The temperature acts on the reward only (the
paper's table A.3); ``V`` must be the soft value of the tempered reward. SIR
(``resampling="multinomial"`` or ``"systematic"``) resamples the particles after every
depth and resets the weights; SIS (``resampling=None``) never resamples. Particles
carry their whole ancestry (ancestor indices are recorded per depth and traced back
at the end), so the drawn trajectory is a consistent state-action sequence.

At the end one trajectory is drawn, as in the paper: SIR resamples the last depth
(alg. 1, line 10) and picks one of the resampled particles uniformly (line 13); SIS
picks one by weight (alg. 2, line 10). Its first action is the one to execute;
``plan`` returns its whole action sequence ``controls[H, nu]``.

Diagnostics (:class:`vimpc.types.PlanInfo`): ``costs[N]`` trajectory costs of the final
particles (untempered, with the problem's terminal cost), ``log_weights[N]`` their
final normalised log-weights (for SIR: the weights the last resampling acts on),
``ess`` the final ESS, ``ess_per_depth[H]`` the ESS after the weight update at each
depth (before any resampling), and ``num_finite`` the fewest particles with a finite
weight at any depth: 0 flags a depth where every weight was ``-inf`` (the weights
were then reset to uniform, never NaN). :func:`normalized_ess` turns
``ess_per_depth`` into the normalised ESS of app. A.8.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from vimpc import optimality as opt
from vimpc.particles import (
    check_fill,
    check_nominal,
    particle_components,
    particle_posterior,
    resample,
    resample_uniforms,
    resample_with,
    shift_sequences,
    take_rows,
    uniform_log_weights,
)
from vimpc.planners._info import plan_info
from vimpc.planners.proposals import (
    FunctionValue,
    GaussianProposal,
    MixtureProposal,
    PlanProposal,
    Proposal,
    UniformProposal,
    Value,
    ZeroValue,
)
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key, PlanInfo, Planner

RESAMPLINGS = ("multinomial", "systematic", None)
PROPOSALS = ("plan", "mixture", "gaussian", "uniform")


class SMCState(NamedTuple):
    """State of an SMC planner (no key, no configuration).

    Attributes:
        controls: ``[H, nu]`` the last drawn plan (shifted by ``shift``); the
            nominal of :class:`~vimpc.planners.proposals.PlanProposal`.
        particles: ``[N, H, nu]`` the last plan's particle action sequences.
        log_weights: ``[N]`` their normalised log-weights.
        proposal: the proposal module (its parameters are leaves: a learned policy
            can be swapped in without a retrace).
        value: the value module.
        step: ``[]`` int32, MPC steps planned so far.
    """

    controls: Array
    particles: Array
    log_weights: Array
    proposal: Proposal
    value: Value
    step: Array


class SMCParticles(NamedTuple):
    """The particle system of one SMC sweep (leading axis: particle).

    Attributes:
        actions: ``[N, H, nu]`` the particles' action sequences (their ancestry).
        states: ``[N, H + 1, nx]`` their state sequences, from the current state.
        costs: ``[N]`` trajectory costs (sum of step costs plus terminal cost).
        log_weights: ``[N]`` final normalised log-weights.
        ess_per_depth: ``[H]`` ESS after the weight update at each depth.
        num_finite: ``[]`` int32, fewest particles with a finite weight at any depth.
        index: ``[]`` int32, the drawn particle.
    """

    actions: Array
    states: Array
    costs: Array
    log_weights: Array
    ess_per_depth: Array
    num_finite: Array
    index: Array


def normalized_ess(ess_per_depth: Array, num_samples: int) -> Array:
    """Normalised ESS of app. A.8: ``(prod_i ESS_i / N)^(1 / h)``.

    The paper calls it a harmonic mean; its formula is the geometric mean of the
    per-depth ratios, which is what this computes.

    Args:
        ess_per_depth: ``[H]`` ESS after each depth (``PlanInfo.ess_per_depth``).
        num_samples: N.

    Returns:
        ``[]`` in ``(0, 1]``.
    """
    ratio = jnp.clip(
        ess_per_depth / num_samples, jnp.finfo(ess_per_depth.dtype).tiny, 1.0
    )
    return jnp.exp(jnp.mean(jnp.log(ratio)))


def _is_traced(x: Array) -> bool:
    return isinstance(x, jax.core.Tracer)


def _check_proposal(
    key: Key, proposal: Proposal, state: Array, nominal: Array, num: int
) -> None:
    """Raise a ValueError if a concrete proposal gives a non-finite log-density."""
    states = jnp.broadcast_to(state, (num,) + state.shape)
    actions, log_prob = proposal.sample(key, states, nominal)
    if tuple(actions.shape) != (num,) + nominal.shape or tuple(log_prob.shape) != (
        num,
    ):
        raise ValueError(
            f"proposal.sample must return actions [N={num}, nu={nominal.shape[0]}] and "
            f"log_prob [N], got shapes {tuple(actions.shape)} and "
            f"{tuple(log_prob.shape)}"
        )
    if _is_traced(log_prob):
        return  # under jit: non-finite entries are flagged by num_finite instead
    bad = ~jnp.isfinite(log_prob)
    if bool(jnp.any(bad)):
        first = int(jnp.argmax(bad))
        raise ValueError(
            f"proposal {type(proposal).__name__} gave a non-finite log-density "
            f"({float(log_prob[first])}) for {int(bad.sum())} of {num} actions at the "
            f"current state"
        )


def _value_name(value: Value) -> str:
    fn = getattr(value, "fn", None)
    inner = getattr(fn, "__name__", None) or (type(fn).__name__ if fn else None)
    return f"{type(value).__name__}({inner})" if inner else type(value).__name__


def check_value(value: Value, states: Array) -> None:
    """Raise a ValueError unless ``value.value(states[N, nx])`` has shape ``[N]``.

    Only shapes are computed (``jax.eval_shape``), so this is cheap and also holds
    under ``jit``: a value returning ``[N, 1]`` would otherwise broadcast against
    the ``[N]`` weights into ``[N, N]``.

    Args:
        value: the value module.
        states: ``[N, nx]`` states (or their shape-dtype structs).

    Raises:
        ValueError: naming the value and the shape it returned.
    """
    try:
        shape = tuple(jax.eval_shape(value.value, states).shape)
    except (TypeError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else repr(err)
        raise ValueError(
            f"value {_value_name(value)} failed on states of shape "
            f"{tuple(states.shape)}: {first}"
        ) from None
    if shape != tuple(states.shape[:1]):
        raise ValueError(
            f"value {_value_name(value)} must return one value per particle, shape "
            f"[N={states.shape[0]}], got shape {shape}"
        )


def load_value(spec: str) -> Value:
    """The value that a ``MODULE:NAME`` reference names.

    NAME is a :class:`~vimpc.planners.proposals.Value` module, or a function of one
    state ``(state[nx]) -> []`` (wrapped in
    :class:`~vimpc.planners.proposals.FunctionValue`).

    Raises:
        ValueError: a reference that does not resolve or names something else.
    """
    from vimpc._loading import load_attribute

    _, found = load_attribute(
        spec, "value", lambda v: isinstance(v, Value) or callable(v)
    )
    if isinstance(found, Value):
        return found
    if isinstance(found, type) or not callable(found):
        raise ValueError(
            f"value {spec!r} is a {type(found).__name__}, not a Value or a function"
        )
    return FunctionValue(found)


def smc_particles(
    key: Key,
    problem: Any,
    *,
    proposal: Proposal,
    value: Value,
    nominal: Array,
    num_samples: int,
    temperature: float | Array = 1.0,
    resampling: str | None = "multinomial",
    ess_threshold: float | None = None,
) -> SMCParticles:
    """One SMC planning sweep from ``problem.state`` (alg. 1 and 2, one MPC step).

    Args:
        key: randomness (proposal, model, resampling, final draw).
        problem: offers ``state[nx]``, ``init_step(key, N) -> step_state`` and
            ``step(key, step_state, states[N, nx], actions[N, nu]) -> (next_states,
            costs[N])`` (DESIGN.md section 3); the step state is resampled with the
            particles, so a TS-infinity particle keeps its ensemble member. An
            optional ``terminal_fn(state) -> cost`` is added at the last depth.
        proposal: ``pi(a | s)``.
        value: ``V(s)``.
        nominal: ``[H, nu]`` the previous plan, passed to the proposal depth by depth.
        num_samples: N particles.
        temperature: > 0, divides the reward.
        resampling: ``"multinomial"``, ``"systematic"`` (SIR) or ``None`` (SIS).
        ess_threshold: ``None`` resamples after every depth (alg. 1); a value in
            ``(0, 1]`` resamples only at the depths where ``ESS < ess_threshold * N``
            (adaptive resampling, Liu & Chen 1995), keeping the weights in between.

    Returns:
        The particles, their weights and the drawn index.
    """
    horizon = nominal.shape[0]
    dtype = nominal.dtype
    state0 = jnp.asarray(problem.state)
    states0 = jnp.broadcast_to(state0, (num_samples,) + state0.shape)
    terminal_fn = getattr(problem, "terminal_fn", None)
    uniform = uniform_log_weights(num_samples, dtype)
    identity = jnp.arange(num_samples, dtype=jnp.int32)

    def draw(key_prop, states, nominal_t):
        actions, log_q = proposal.sample(key_prop, states, nominal_t)
        ok = jnp.all(jnp.isfinite(actions), axis=-1)
        # A broken proposal must not turn into NaN controls: its actions become 0
        # and their weights -inf.
        actions = jnp.where(
            jnp.isfinite(actions), jnp.clip(actions, CONTROL_LOW, CONTROL_HIGH), 0.0
        )
        return actions, log_q, ok

    def depth(carry, inputs):
        unsampled, pending, step_state, log_w, cum_cost, v_now, min_finite = carry
        keys_t, nominal_t, t, drawn, uniforms = inputs
        key_prop, key_step, _ = keys_t
        # The states are resampled here, one depth late, from the loop's carried
        # buffer: gathered in the depth that computed them, XLA CPU fused the model
        # step into the gather and reran it per gathered element.
        states = unsampled[pending]
        if drawn is None:
            actions, log_q, ok = draw(key_prop, states, nominal_t)
        else:
            actions, log_q, ok = drawn
        next_states, costs = problem.step(key_step, step_state, states, actions)
        costs = costs.astype(dtype)
        if terminal_fn is not None:
            terminal = jax.vmap(terminal_fn)(next_states).astype(dtype)
            costs = costs + jnp.where(
                t == horizon - 1, terminal, jnp.zeros_like(terminal)
            )
        costs = opt.sanitize(costs)
        v_next = value.value(next_states).astype(dtype)
        # Eq. (3.3) with the one-sample estimate log E[exp V(s_t)] ~ V(s_t).
        advantage = -costs / temperature - log_q.astype(dtype) + v_next - v_now
        advantage = jnp.where(ok & jnp.isfinite(advantage), advantage, -jnp.inf)
        log_w = log_w + advantage
        num_finite = jnp.isfinite(log_w).sum().astype(jnp.int32)
        log_w = opt.normalize(log_w)  # uniform, not NaN, if every weight is -inf
        ess = opt.effective_sample_size(log_w)
        cum_cost = cum_cost + costs
        if resampling is not None:
            # The last depth is resampled by the final draw instead (alg. 1, 10-13).
            is_inner = t < horizon - 1
            if ess_threshold is not None:
                is_inner = is_inner & (ess < ess_threshold * num_samples)
            ancestors = jnp.where(
                is_inner, resample_with(log_w, uniforms, resampling), identity
            )
            step_state = take_rows(step_state, ancestors)
            cum_cost = cum_cost[ancestors]
            v_next = v_next[ancestors]
            log_w = jnp.where(is_inner, uniform, log_w)
        else:
            ancestors = identity
        carry = (
            next_states,
            ancestors,
            step_state,
            log_w,
            cum_cost,
            v_next,
            jnp.minimum(min_finite, num_finite),
        )
        return carry, (actions, next_states, ancestors, ess)

    key_steps, key_draw = jax.random.split(key)
    # One key per depth, and one more for what stays fixed along each particle.
    keys = jax.random.split(key_steps, horizon + 1)
    check_value(value, states0)
    v0 = value.value(states0).astype(dtype)
    init = (
        states0,
        identity,
        problem.init_step(keys[horizon], num_samples),
        uniform,
        jnp.zeros((num_samples,), dtype),
        v0,
        jnp.asarray(num_samples, jnp.int32),
    )
    depth_keys = jax.vmap(lambda k: jax.random.split(k, 3))(keys[:horizon])
    drawn = None
    if not proposal.uses_state:
        # The draws of every depth at once, before the sweep: one vectorised
        # computation instead of H small ones inside the loop (the same numbers,
        # since they depend on the key and the nominal only).
        drawn = jax.vmap(lambda k, nom: draw(k, states0, nom))(
            depth_keys[:, 0], nominal
        )
    uniforms = None
    if resampling is not None:
        # Like the draws, the resampling's uniforms depend on the keys only.
        uniforms = jax.vmap(
            lambda k: resample_uniforms(k, num_samples, resampling, dtype)
        )(depth_keys[:, 2])
    inputs = (depth_keys, nominal, jnp.arange(horizon), drawn, uniforms)
    (_, _, _, log_w, cum_cost, _, min_finite), (actions, states, ancestors, ess) = (
        jax.lax.scan(depth, init, inputs)
    )

    # Trace every final particle back through the recorded ancestors: the records of
    # depth t are indexed by the particles before the resampling that followed t.
    previous = jnp.concatenate([identity[None], ancestors[:-1]], axis=0)

    def back(index, ancestors_prev):
        return ancestors_prev[index], index

    # Only the indices are traced back; the records are gathered once afterwards.
    _, path_index = jax.lax.scan(back, identity, previous, reverse=True)  # [H, N]
    path_actions = jnp.take_along_axis(actions, path_index[..., None], axis=1)
    path_states = jnp.take_along_axis(states, path_index[..., None], axis=1)
    path_actions = jnp.swapaxes(path_actions, 0, 1)  # [N, H, nu]
    path_states = jnp.concatenate(
        [states0[:, None], jnp.swapaxes(path_states, 0, 1)], axis=1
    )

    if resampling is None:
        index = jax.random.categorical(key_draw, log_w)  # alg. 2, line 10
    else:
        key_res, key_pick = jax.random.split(key_draw)
        final = resample(key_res, log_w, resampling)  # alg. 1, line 10
        index = final[jax.random.randint(key_pick, (), 0, num_samples)]  # line 13
    return SMCParticles(
        actions=path_actions,
        states=path_states,
        costs=cum_cost,
        log_weights=log_w,
        ess_per_depth=ess,
        num_finite=min_finite,
        index=index.astype(jnp.int32),
    )


def _make_proposal(
    proposal: str | Proposal, noise_std: float, plan_fraction: float
) -> Proposal:
    if isinstance(proposal, Proposal):
        return proposal
    if proposal == "plan":
        return PlanProposal(noise_std)
    if proposal == "gaussian":
        return GaussianProposal(noise_std)
    if proposal == "uniform":
        return UniformProposal()
    if proposal == "mixture":
        return MixtureProposal(
            (PlanProposal(noise_std), GaussianProposal(noise_std)),
            (plan_fraction, 1.0 - plan_fraction),
        )
    raise ValueError(
        f"proposal must be one of {PROPOSALS} or a Proposal, got {proposal!r}"
    )


def _sac_references(
    proposal: Any, value: Any, temperature: Any, action_dim: int
) -> tuple[Any, Any]:
    """``sac:RUN_DIR`` proposals and values resolved to the run's policy and value."""
    from vimpc.rl.saved_run import SAC_SCHEME

    is_sac = [
        isinstance(x, str) and x.startswith(SAC_SCHEME) for x in (proposal, value)
    ]
    if not any(is_sac):
        return proposal, value
    from vimpc.rl.saved_run import load_sac_reference

    if is_sac[0]:
        run = load_sac_reference(proposal)
        if run.task.action_dim != action_dim:
            raise ValueError(
                f"proposal {proposal!r}: the SAC run acts in {run.task.action_dim} "
                f"dimensions, the planner in {action_dim}"
            )
        proposal = run.proposal()
    if is_sac[1]:
        value = load_sac_reference(value).smc_value(float(temperature))
    return proposal, value


def smc(
    *,
    horizon: int,
    action_dim: int,
    num_samples: int = 1000,
    temperature: float | Array = 1.0,
    noise_std: float | Array = 0.5,
    resampling: str | None = "multinomial",
    proposal: str | Proposal = "plan",
    value: Value | str | None = None,
    plan_fraction: float = 0.5,
    init_mean: float = 0.0,
    fill: str = "last",
    ess_threshold: float | None = None,
) -> Planner:
    """An SMC planner: SIR (alg. 1) or SIS (alg. 2) of Piché et al. 2019.

    Args:
        horizon: H, the planning depth.
        action_dim: nu.
        num_samples: N >= 1 particles.
        temperature: > 0, divides the reward ``-cost`` in eq. (3.3).
        noise_std: > 0, standard deviation of the built-in Gaussian proposals.
        resampling: ``"multinomial"`` or ``"systematic"`` (SIR), ``None`` (SIS).
        proposal: ``"plan"`` (isotropic around the shifted previous plan, the
            default for closed loop), ``"mixture"`` (``plan_fraction`` of the
            particles around the previous plan, the rest around 0),
            ``"gaussian"`` (isotropic around 0, the paper's toy), ``"uniform"``,
            ``"sac:RUN_DIR"`` (the policy of a ``vimpc train --planner sac`` run,
            SMCP's proposal), or any :class:`~vimpc.planners.proposals.Proposal`.
        value: ``V(s)``, a ``MODULE:NAME`` reference to one (:func:`load_value`),
            or ``"sac:RUN_DIR"`` (that run's soft value over ``c T``,
            :meth:`vimpc.rl.saved_run.LoadedSAC.smc_value`); default
            :class:`~vimpc.planners.proposals.ZeroValue`.
        plan_fraction: in ``[0, 1]``, the previous plan's share in ``"mixture"``.
        init_mean: the constant control of ``init`` when it gets no nominal, and
            what ``fill="init"`` appends (default 0, the mean of the built-in
            proposals).
        fill: how ``shift`` fills the tail, ``"last"`` (repeat) or ``"init"``
            (``init_mean``).
        ess_threshold: ``None`` (alg. 1) resamples after every depth; a value in
            ``(0, 1]`` resamples only when ``ESS < ess_threshold * N`` (adaptive
            resampling; ignored by SIS).

    Returns:
        The planner. ``plan`` returns the drawn particle's action sequence.

    Raises:
        ValueError: for N < 1, a temperature or noise_std <= 0, an unknown
            resampling, proposal or fill.
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if action_dim < 1:
        raise ValueError(f"action_dim must be >= 1, got {action_dim}")
    if num_samples < 1:
        raise ValueError(f"num_samples must be >= 1, got {num_samples}")
    if isinstance(temperature, int | float) and not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    if isinstance(noise_std, int | float) and not noise_std > 0:
        raise ValueError(f"noise_std must be > 0, got {noise_std}")
    if resampling not in RESAMPLINGS:
        raise ValueError(f"resampling must be one of {RESAMPLINGS}, got {resampling!r}")
    if not 0.0 <= plan_fraction <= 1.0:
        raise ValueError(f"plan_fraction must be in [0, 1], got {plan_fraction}")
    check_fill(fill)
    if ess_threshold is not None and not 0.0 < ess_threshold <= 1.0:
        raise ValueError(
            f"ess_threshold must be in (0, 1] or None, got {ess_threshold}"
        )
    proposal, value = _sac_references(proposal, value, temperature, action_dim)
    proposal_module = _make_proposal(proposal, noise_std, plan_fraction)
    if isinstance(value, str):
        value = load_value(value)
    value_module = ZeroValue() if value is None else value
    if not isinstance(value_module, Value):
        raise ValueError(
            f"value must be a vimpc Value module, got {type(value).__name__}"
        )
    shape = (horizon, action_dim)

    def init(key: Key, nominal: Array | None = None) -> SMCState:
        del key
        check_nominal(nominal, horizon, action_dim)
        if nominal is None:
            nominal = jnp.full(shape, init_mean, jnp.float32)
        nominal = jnp.clip(jnp.asarray(nominal), CONTROL_LOW, CONTROL_HIGH)
        return SMCState(
            controls=nominal,
            particles=jnp.broadcast_to(nominal, (num_samples,) + shape),
            log_weights=uniform_log_weights(num_samples, nominal.dtype),
            proposal=proposal_module,
            value=value_module,
            step=jnp.zeros((), jnp.int32),
        )

    def plan(key: Key, state: SMCState, problem) -> tuple[Array, SMCState, PlanInfo]:
        key_check, key_sweep = jax.random.split(key)
        _check_proposal(
            key_check,
            state.proposal,
            jnp.asarray(problem.state),
            state.controls[0],
            num_samples,
        )
        parts = smc_particles(
            key_sweep,
            problem,
            proposal=state.proposal,
            value=state.value,
            nominal=state.controls,
            num_samples=num_samples,
            temperature=temperature,
            resampling=resampling,
            ess_threshold=ess_threshold,
        )
        controls = parts.actions[parts.index]
        info = plan_info(
            parts.costs,
            parts.log_weights,
            component_weights=jnp.ones((1,), parts.costs.dtype),
            ess_per_depth=parts.ess_per_depth,
            ess=parts.ess_per_depth[-1],
            num_finite=parts.num_finite,
        )
        new_state = state._replace(
            controls=controls,
            particles=parts.actions,
            log_weights=parts.log_weights,
            step=state.step + 1,
        )
        return controls, new_state, info

    def shift(state: SMCState, num_steps: int) -> SMCState:
        controls, particles = shift_sequences(
            (state.controls, state.particles),
            num_steps,
            fill,
            shape=(num_samples,) + shape,
            init_value=init_mean,
        )
        return state._replace(controls=controls, particles=particles)

    def posterior(key: Key, state: SMCState, num: int) -> tuple[Array, Array]:
        # Draws by weight from the last particles (SIS weights are often degenerate).
        return particle_posterior(
            key, state.particles, state.log_weights, num, by_weight=True
        )

    def components(state: SMCState) -> tuple[Array, Array]:
        # The last plan's weighted particles themselves (no resampling noise).
        return particle_components(state.particles, state.log_weights)

    return Planner(init, plan, shift, posterior, horizon, action_dim, components)


def smc_sir(
    *,
    horizon: int,
    action_dim: int,
    num_samples: int = 1000,
    temperature: float | Array = 1.0,
    noise_std: float | Array = 0.5,
    resampling: str = "multinomial",
    proposal: str | Proposal = "plan",
    value: Value | str | None = None,
    plan_fraction: float = 0.5,
    init_mean: float = 0.0,
    fill: str = "last",
    ess_threshold: float | None = None,
) -> Planner:
    """SMCP with Sequential Importance Resampling (alg. 1); see :func:`smc`.

    Args:
        horizon: H, the planning depth.
        action_dim: nu.
        num_samples: N >= 1 particles.
        temperature: > 0, divides the reward ``-cost`` in eq. (3.3).
        noise_std: > 0, standard deviation of the built-in Gaussian proposals.
        resampling: ``"multinomial"`` or ``"systematic"``.
        proposal: ``"plan"`` (around the shifted previous plan), ``"mixture"``,
            ``"gaussian"`` (around 0), ``"uniform"`` or a
            :class:`~vimpc.planners.proposals.Proposal`.
        value: ``V(s)``, or a ``MODULE:NAME`` reference to one
            (:func:`load_value`); default :class:`~vimpc.planners.proposals.ZeroValue`.
        plan_fraction: in ``[0, 1]``, the previous plan's share in ``"mixture"``.
        init_mean: the constant control of ``init`` when it gets no nominal, and
            what ``fill="init"`` appends (default 0, the mean of the built-in
            proposals).
        fill: how ``shift`` fills the tail, ``"last"`` (repeat) or ``"init"``
            (``init_mean``).
        ess_threshold: ``None`` resamples after every depth; a value in ``(0, 1]``
            resamples only when ``ESS < ess_threshold * N``.

    Returns:
        The planner.
    """
    if resampling is None:
        raise ValueError(
            "smc_sir needs resampling 'multinomial' or 'systematic', got None"
        )
    return smc(
        horizon=horizon,
        action_dim=action_dim,
        num_samples=num_samples,
        temperature=temperature,
        noise_std=noise_std,
        resampling=resampling,
        proposal=proposal,
        value=value,
        plan_fraction=plan_fraction,
        init_mean=init_mean,
        fill=fill,
        ess_threshold=ess_threshold,
    )


def smc_sis(
    *,
    horizon: int,
    action_dim: int,
    num_samples: int = 1000,
    temperature: float | Array = 1.0,
    noise_std: float | Array = 0.5,
    proposal: str | Proposal = "plan",
    value: Value | str | None = None,
    plan_fraction: float = 0.5,
    init_mean: float = 0.0,
    fill: str = "last",
) -> Planner:
    """SMCP with Sequential Importance Sampling, never resampling (alg. 2); see smc.

    Args:
        horizon: H, the planning depth.
        action_dim: nu.
        num_samples: N >= 1 particles.
        temperature: > 0, divides the reward ``-cost`` in eq. (3.3).
        noise_std: > 0, standard deviation of the built-in Gaussian proposals.
        proposal: ``"plan"`` (around the shifted previous plan), ``"mixture"``,
            ``"gaussian"`` (around 0), ``"uniform"`` or a
            :class:`~vimpc.planners.proposals.Proposal`.
        value: ``V(s)``, or a ``MODULE:NAME`` reference to one
            (:func:`load_value`); default :class:`~vimpc.planners.proposals.ZeroValue`.
        plan_fraction: in ``[0, 1]``, the previous plan's share in ``"mixture"``.
        init_mean: the constant control of ``init`` when it gets no nominal, and
            what ``fill="init"`` appends (default 0, the mean of the built-in
            proposals).
        fill: how ``shift`` fills the tail, ``"last"`` (repeat) or ``"init"``
            (``init_mean``).

    Returns:
        The planner.
    """
    return smc(
        horizon=horizon,
        action_dim=action_dim,
        num_samples=num_samples,
        temperature=temperature,
        noise_std=noise_std,
        resampling=None,
        proposal=proposal,
        value=value,
        plan_fraction=plan_fraction,
        init_mean=init_mean,
        fill=fill,
    )


__all__ = [
    "RESAMPLINGS",
    "SMCParticles",
    "SMCState",
    "check_value",
    "load_value",
    "normalized_ess",
    "resample",
    "smc",
    "smc_particles",
    "smc_sir",
    "smc_sis",
]
