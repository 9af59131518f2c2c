"""Replay buffer of transitions for model-based RL (host-side NumPy).

The data set ``D`` of Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202,
alg. 1 and sec. 2.1): every transition ``(s, a, s')`` seen in the true environment.
The buffer is an immutable NamedTuple; :meth:`ReplayBuffer.add` returns a new one.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ReplayBuffer(NamedTuple):
    """Transitions ``(s, a, s')``, float32.

    Attributes:
        states: ``[B, nx]``.
        actions: ``[B, nu]`` normalised.
        next_states: ``[B, nx]``.
    """

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray

    @staticmethod
    def empty(state_dim: int, action_dim: int) -> ReplayBuffer:
        """A buffer with no transitions."""
        return ReplayBuffer(
            np.zeros((0, state_dim), np.float32),
            np.zeros((0, action_dim), np.float32),
            np.zeros((0, state_dim), np.float32),
        )

    @property
    def size(self) -> int:
        """Number of transitions."""
        return int(self.states.shape[0])

    def add(self, states, actions, next_states) -> ReplayBuffer:
        """A new buffer with the transitions ``[T, nx], [T, nu], [T, nx]`` appended.

        Raises:
            ValueError: shapes that do not match the buffer's.
        """
        states = np.asarray(states, np.float32)
        actions = np.asarray(actions, np.float32)
        next_states = np.asarray(next_states, np.float32)
        nx, nu = self.states.shape[1], self.actions.shape[1]
        num = states.shape[0] if states.ndim == 2 else -1
        if (
            states.shape != (num, nx)
            or next_states.shape != (num, nx)
            or actions.shape != (num, nu)
        ):
            raise ValueError(
                f"transitions must have shapes [T, {nx}], [T, {nu}], [T, {nx}], got "
                f"{states.shape}, {actions.shape}, {next_states.shape}"
            )
        return ReplayBuffer(
            np.concatenate([self.states, states]),
            np.concatenate([self.actions, actions]),
            np.concatenate([self.next_states, next_states]),
        )

    def require_data(self) -> None:
        """Raise a ValueError if the buffer holds no transition."""
        if self.size == 0:
            raise ValueError(
                "the replay buffer is empty: collect data before fitting a model"
            )
