"""Model-based RL: replay buffer, the PETS/PaETS loop, host episodes, checkpoints."""

from vimpc.rl.buffer import ReplayBuffer
from vimpc.rl.config import LoopConfig, apply_overrides
from vimpc.rl.loop import LoopState, oracle_episodes, train

__all__ = [
    "LoopConfig",
    "LoopState",
    "ReplayBuffer",
    "apply_overrides",
    "oracle_episodes",
    "train",
]
