"""sb3-contrib's LSTM policy, with the sequence pass in one call where it can be.

sb3-contrib's ``RecurrentActorCriticPolicy._process_sequence`` steps the LSTM one time
step at a time in Python whenever any sequence of a batch starts an episode, which in
training is nearly always (RecurrentPPO cuts its sequences at episode starts). Then the
only reset is at a sequence's first step, so the states can be reset there and the
whole sequence passed to ``torch.nn.LSTM`` at once: the same computation, measured 10x
faster on this machine (16 384 steps of ``ftc-gym train --algo ppo_lstm``: 50 s against
5 s). A batch with an episode start inside a sequence falls back to sb3-contrib's loop.

``ftc-gym train --algo ppo_lstm`` uses :class:`SequenceLstmPolicy` for the zoo file's
``MlpLstmPolicy``; the weights and settings are sb3-contrib's, so a saved policy names
sb3-contrib's class (:func:`ftc_gym.agents.rl.save_policy`) and loads as this one.
"""

from __future__ import annotations

import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from torch import nn

__all__ = ["SequenceLstmPolicy"]


class SequenceLstmPolicy(RecurrentActorCriticPolicy):
    """:class:`RecurrentActorCriticPolicy` whose LSTM pass is one call per batch when
    episodes start only at the sequences' first steps (see the module docstring)."""

    @staticmethod
    def _process_sequence(
        features: th.Tensor,
        lstm_states: tuple[th.Tensor, th.Tensor],
        episode_starts: th.Tensor,
        lstm: nn.LSTM,
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        n_seq = lstm_states[0].shape[1]
        # (n_seq * length, features) -> (length, n_seq, features), as sb3-contrib shapes it
        seq = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
        starts = episode_starts.reshape((n_seq, -1)).swapaxes(0, 1)
        if not th.all(starts[1:] == 0.0):
            return RecurrentActorCriticPolicy._process_sequence(
                features, lstm_states, episode_starts, lstm
            )
        keep = (1.0 - starts[0]).view(1, n_seq, 1)  # zero the states of new episodes
        out, states = lstm(seq, (keep * lstm_states[0], keep * lstm_states[1]))
        return th.flatten(out.transpose(0, 1), start_dim=0, end_dim=1), states
