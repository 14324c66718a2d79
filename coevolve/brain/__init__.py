"""The controller: feed-forward network, running observation normaliser, per-episode policy."""

from coevolve.brain.network import HIDDEN, Network, Weights, n_params
from coevolve.brain.normaliser import Normaliser
from coevolve.brain.policy import ACTION_NOISE_STD, MAX_STEPS, OBS_CLIP, Policy

__all__ = [
    "ACTION_NOISE_STD",
    "HIDDEN",
    "MAX_STEPS",
    "OBS_CLIP",
    "Network",
    "Normaliser",
    "Policy",
    "Weights",
    "n_params",
]
