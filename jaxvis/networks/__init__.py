"""Feature networks (CNN, attention, frame stacks, CNN-LSTM) and actor/critic heads.

Most code needs only :func:`make_networks` with a :class:`NetworkConfig`, plus the pure
distribution helpers. The attention scores are usable on their own:
``luong_attention(x)`` and ``bahdanau_attention(x, scale)`` on ``[..., H, W, C]`` maps.
"""

from jaxvis.networks.attention import (
    SelfAttention,
    bahdanau_attention,
    bahdanau_scale_init,
    combine_attention,
    luong_attention,
)
from jaxvis.networks.cnn import ChannelAffine, ConvBlock, FeatureNetwork
from jaxvis.networks.distributions import (
    gaussian_entropy,
    gaussian_entropy_per_dim,
    gaussian_log_prob,
    gaussian_log_prob_per_dim,
    log_one_minus_tanh_sq,
    sample_clipped_gaussian,
    sample_gaussian,
    sample_tanh_gaussian,
    tanh_gaussian_log_prob,
    tanh_gaussian_mode,
)
from jaxvis.networks.factory import NetworkConfig, Networks, Params, make_networks
from jaxvis.networks.heads import EnsembleQHead, GaussianActorHead, QHead, ValueHead
from jaxvis.networks.mlp import MLP
from jaxvis.networks.recurrent import FrameLSTM, KerasLSTMCell

__all__ = [
    "MLP",
    "ChannelAffine",
    "ConvBlock",
    "EnsembleQHead",
    "FeatureNetwork",
    "FrameLSTM",
    "GaussianActorHead",
    "KerasLSTMCell",
    "NetworkConfig",
    "Networks",
    "Params",
    "QHead",
    "SelfAttention",
    "ValueHead",
    "bahdanau_attention",
    "bahdanau_scale_init",
    "combine_attention",
    "gaussian_entropy",
    "gaussian_entropy_per_dim",
    "gaussian_log_prob",
    "gaussian_log_prob_per_dim",
    "log_one_minus_tanh_sq",
    "luong_attention",
    "make_networks",
    "sample_clipped_gaussian",
    "sample_gaussian",
    "sample_tanh_gaussian",
    "tanh_gaussian_log_prob",
    "tanh_gaussian_mode",
]
