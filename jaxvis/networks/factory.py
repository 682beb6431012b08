"""Builds every algorithm's networks from one typed :class:`NetworkConfig`.

Parameter sharing (docs/protocol.md §6): all algorithms share **one** feature-network
parameter set between actor, critics and baseline (the original embedded one Keras
FeatureNetwork in all of them).
:func:`make_networks` therefore returns a :class:`Networks` bundle of pure functions over a
single params dict::

    params = {
        'torso':       FeatureNetwork params (conv blocks, attention scales, norm, MLP),
        'batch_stats': torso running statistics (only with norm='batch'; not trainable),
        'actor':       GaussianActorHead params,      # if 'actor' in config.heads
        'critic':      EnsembleQHead params [num_q, ...],  # if 'critic' in config.heads
        'baseline':    ValueHead params,              # if 'baseline' in config.heads
    }

Heads take torso features, so a loss computes ``features`` once per image batch and feeds
several heads; gradients reach ``params['torso']`` from whichever heads a loss uses. An agent
that wants a target critic with the online torso (the original SAC) passes
``{'torso': params['torso'], 'critic': target_critic}``; one that wants a target torso copies
the subtree. Per-loss optimisers act on the same params, masked with ``optax.masked``.

Goals (HER). With ``goal_conditioned`` the observations are (state, goal) pairs: the goal image
goes through the same torso weights and the actor sees ``concat(f(s), f(g))``; the critics see
it too iff ``critic_sees_goal``. That bundle is ``jaxvis.networks.goal.GoalPairNetworks``, built
by ``goal.make_agent_networks``; :func:`make_networks` builds the plain-observation one.
"""

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from jaxvis.networks.cnn import FeatureNetwork
from jaxvis.networks.heads import LOG_STD_BOUNDS, EnsembleQHead, GaussianActorHead, ValueHead
from jaxvis.networks.mlp import VectorTorso
from jaxvis.types import Params
from jaxvis.validation import check_bool, check_choice, check_field, check_int, is_int, is_real

ATTENTIONS = ("none", "luong", "bahdanau")
ARCHS = (0, 1, 2, 3)
ATTENTION_FORMS = ("row", "spatial")
NORMS = ("auto", "affine", "batch", "none")
POLICIES = ("clipped_gaussian", "tanh_gaussian")
HEADS = ("actor", "critic", "baseline")
TORSOS = ("cnn", "mlp")
_WIDTH_FIELDS = (
    "vector_hidden",
    "conv_filters",
    "torso_hidden",
    "actor_hidden",
    "q_state_hidden",
    "q_action_hidden",
    "q_hidden",
    "value_hidden",
)


def _check_widths(name: str, value: Any) -> None:
    """Raises ValueError unless ``value`` is a non-empty tuple of positive ints."""
    ok = isinstance(value, tuple) and len(value) > 0 and all(is_int(w) and w >= 1 for w in value)
    check_field("NetworkConfig", name, value, ok, "non-empty tuple of ints >= 1")


@dataclass(frozen=True, kw_only=True)
class NetworkConfig:
    """Static description of the feature network and heads (defaults: the original code)."""

    # Feature network (docs/protocol.md §11-§13).
    torso: str = "cnn"  # 'cnn': uint8 images; 'mlp': float state vectors [D] (vector_hidden)
    vector_hidden: tuple[int, ...] = (256, 256)  # widths of the 'mlp' torso; last = features
    attention: str = "none"  # 'none' | 'luong' | 'bahdanau' (paper Sec. III-C)
    arch: int = 0  # attention combine 0-3 (paper Fig. 3); unused with attention='none'
    attention_form: str = "row"  # 'row': along W per row (original); 'spatial': all H*W
    norm: str = "auto"  # 'affine' | 'batch' | 'none'; 'auto' = affine, none with the LSTM
    frame_stack: int = 1  # S stacked frames (paper: 7); 1 = single image input
    use_lstm: bool = False  # CNN-LSTM torso over the S frames (needs frame_stack > 1)
    lstm_units: int = 7  # LSTM width; 7 as the original (stack_size)
    conv_filters: tuple[int, ...] = (16, 32, 32)  # filters of the 5x5 stride-2 conv blocks
    torso_hidden: tuple[int, ...] = (128, 128, 64)  # Dense widths; last = feature size
    # Frames per call of the conv blocks (0: all at once; None: cnn.auto_conv_chunk, 22
    # Kuka or 32 Racecar frames on the CPU, in at most 8 calls; one call on accelerators).
    # Only the speed, memory and compile time change.
    conv_chunk: int | None = None
    # The original's PPO and non-HER IPG skipped /255 on each episode's first observation:
    # True reads a last mark channel (envs.wrappers.MarkFirstObservation) and leaves marked
    # frames in [0, 255] (docs/protocol.md §16.2).
    first_obs_unscaled: bool = False
    # Heads (docs/protocol.md §14).
    heads: tuple[str, ...] = HEADS  # which heads get params: 'actor', 'critic', 'baseline'
    policy: str = "clipped_gaussian"  # PPO/IPG tanh*bound mean | 'tanh_gaussian' (SAC)
    action_bound: float = 1.0  # symmetric action limit (both envs: 1)
    log_std_init: float = 0.0  # initial state-independent log-std (sigma = 1)
    actor_hidden: tuple[int, ...] = (128, 64)
    num_q: int = 2  # Q critics in the ensemble (SAC: twin; IPG: 1)
    q_state_hidden: tuple[int, ...] = (32, 32)  # Q state branch
    q_action_hidden: tuple[int, ...] = (32,)  # Q action branch
    q_hidden: tuple[int, ...] = (128, 64)  # Q layers after the concat
    value_hidden: tuple[int, ...] = (128, 64, 32)  # V baseline
    goal_conditioned: bool = False  # actor sees concat(f(s), f(g)) (HER)
    critic_sees_goal: bool = True  # Q and V see the goal too (False = original)

    def __post_init__(self) -> None:
        choices = {
            "torso": TORSOS,
            "attention": ATTENTIONS,
            "arch": ARCHS,
            "attention_form": ATTENTION_FORMS,
            "norm": NORMS,
            "policy": POLICIES,
        }
        for name, allowed in choices.items():
            check_choice("NetworkConfig", name, getattr(self, name), allowed)
        for name in ("frame_stack", "lstm_units", "num_q"):
            check_int("NetworkConfig", name, getattr(self, name), 1)
        for name in _WIDTH_FIELDS:
            _check_widths(name, getattr(self, name))
        chunk = self.conv_chunk
        ok = chunk is None or (is_int(chunk) and chunk >= 0)
        check_field("NetworkConfig", "conv_chunk", chunk, ok, "None or int >= 0")
        ok = bool(self.heads) and all(h in HEADS for h in self.heads)
        check_field("NetworkConfig", "heads", self.heads, ok, f"a non-empty tuple of {HEADS}")
        image_only = {"attention": "none", "frame_stack": 1, "use_lstm": False}
        for name, plain in image_only.items():
            if self.torso == "mlp" and getattr(self, name) != plain:
                raise ValueError(
                    f"NetworkConfig.{name}={getattr(self, name)!r} is not allowed with "
                    f"torso='mlp'; allowed: {plain!r} (it is an image option)"
                )
        check_bool("NetworkConfig", "first_obs_unscaled", self.first_obs_unscaled)
        if self.first_obs_unscaled and (self.torso == "mlp" or self.goal_conditioned):
            raise ValueError(
                "NetworkConfig.first_obs_unscaled=True is not allowed with "
                f"torso={self.torso!r}, goal_conditioned={self.goal_conditioned}; allowed: "
                "the CNN torso on plain observations (the original's PPO and non-HER IPG)"
            )
        if self.use_lstm and self.frame_stack < 2:
            raise ValueError(
                f"NetworkConfig.use_lstm=True needs frame_stack >= 2, got {self.frame_stack}"
            )
        bound = self.action_bound
        check_field("NetworkConfig", "action_bound", bound, is_real(bound) and bound > 0, "> 0")

    @property
    def resolved_norm(self) -> str:
        """The norm actually built: 'auto' is the original's choice for this torso."""
        if self.norm != "auto":
            return self.norm
        return "none" if self.use_lstm else "affine"

    @property
    def obs_rank(self) -> int:
        """Dims of one plain observation: 1 (vector), 3 (H, W, C) or 4 (F, H, W, C)."""
        if self.torso == "mlp":
            return 1
        return 3 if self.frame_stack == 1 else 4

    @property
    def obs_dtype(self) -> jnp.dtype:
        """What the torso reads: uint8 images (CNN) or float32 state vectors (MLP)."""
        return jnp.dtype(jnp.float32 if self.torso == "mlp" else jnp.uint8)

    @property
    def critic_goal(self) -> bool:
        """Whether Q and V take ``concat(f(s), f(g))``."""
        return self.goal_conditioned and self.critic_sees_goal


@dataclass(frozen=True)
class Networks:
    """Static bundle of the linen modules plus pure functions of the shared params dict.

    Build it with :func:`make_networks`. Every method is pure and jittable; ``obs`` is
    ``uint8 [..., (S,) H, W, 3]`` (or ``float32 [..., D]`` for the 'mlp' torso), features
    ``[..., F]``, actions ``[..., A]``.
    """

    config: NetworkConfig
    torso: FeatureNetwork
    actor_head: GaussianActorHead
    critic_head: EnsembleQHead
    baseline_head: ValueHead

    def init(self, key: jax.Array, obs: jax.Array, action: jax.Array) -> Params:
        """Initialises the shared params dict (layout in the module docstring).

        Args:
            key: PRNG key.
            obs: example observation, with or without leading batch axes.
            action: example action ``[..., A]`` matching ``obs``' leading axes.
        """
        torso_key, actor_key, critic_key, baseline_key = jax.random.split(key, 4)
        variables = self.torso.init(torso_key, obs)
        params: Params = {"torso": variables["params"]}
        if "batch_stats" in variables:
            params["batch_stats"] = variables["batch_stats"]
        actor_in, critic_in = self._head_inputs(self.torso.apply(variables, obs))
        if "actor" in self.config.heads:
            params["actor"] = self.actor_head.init(actor_key, actor_in)["params"]
        if "critic" in self.config.heads:
            params["critic"] = self.critic_head.init(critic_key, critic_in, action)["params"]
        if "baseline" in self.config.heads:
            params["baseline"] = self.baseline_head.init(baseline_key, critic_in)["params"]
        return params

    def _head_inputs(self, f: jax.Array) -> tuple[jax.Array, jax.Array]:
        """What the actor and the critics read, from the torso features of one observation
        (here ``f`` for both; the pair form widens them)."""
        return f, f

    def _torso_variables(self, params: Params) -> dict[str, Any]:
        variables = {"params": params["torso"]}
        if "batch_stats" in params:
            variables["batch_stats"] = params["batch_stats"]
        return variables

    def features(self, params: Params, obs: jax.Array, *, train: bool = False) -> jax.Array:
        """Torso features ``[..., F]`` of ``obs``. ``train`` only matters with norm='batch':
        True normalises with the batch statistics (the running ones are left unchanged; see
        :meth:`update_batch_stats`)."""
        variables = self._torso_variables(params)
        if train and "batch_stats" in params:
            return self.torso.apply(variables, obs, train=True, mutable=["batch_stats"])[0]
        return self.torso.apply(variables, obs)

    def update_batch_stats(self, params: Params, obs: jax.Array) -> Params:
        """Returns ``params`` with the norm='batch' running statistics updated on ``obs``
        (momentum 0.99, as Keras); identity for the other norms."""
        if "batch_stats" not in params:
            return params
        variables = self._torso_variables(params)
        _, updates = self.torso.apply(variables, obs, train=True, mutable=["batch_stats"])
        return {**params, "batch_stats": updates["batch_stats"]}

    def attention_scores(self, params: Params, obs: jax.Array) -> tuple[jax.Array, ...]:
        """Post-softmax attention weights of every conv block, first block first.

        Row-wise: ``[..., (S,) h_k, w_k, w_k]`` per block ``k``; spatial:
        ``[..., (S,) h_k*w_k, h_k*w_k]``. Empty with ``attention='none'``. The torso runs
        unchunked here (``conv_chunk=0``) so that each block sows its scores once.
        """
        cnn = isinstance(self.torso, FeatureNetwork)
        whole = self.torso.clone(conv_chunk=0) if cnn else self.torso
        _, state = whole.apply(self._torso_variables(params), obs, mutable=["intermediates"])
        blocks = state.get("intermediates", {})
        names = sorted(blocks, key=lambda name: int(name.split("_")[-1]))
        return tuple(blocks[name]["attention"]["scores"][0] for name in names)

    def trainable_mask(self, params: Params) -> Params:
        """Boolean pytree like ``params``: False on ``batch_stats`` (for ``optax.masked``)."""
        return {k: jax.tree.map(lambda _, k=k: k != "batch_stats", v) for k, v in params.items()}

    def actor_apply(self, params: Params, f: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(mean, log_std)`` ``[..., A]`` from :meth:`features`.

        For ``policy='clipped_gaussian'`` the mean is ``bound * tanh(.)``; for
        ``'tanh_gaussian'`` it is the pre-tanh mean (see ``distributions``).
        """
        return self.actor_head.apply({"params": params["actor"]}, f)

    def q_apply(self, params: Params, f: jax.Array, action: jax.Array) -> jax.Array:
        """Q-values ``[..., num_q]`` from :meth:`features` and actions."""
        return self.critic_head.apply({"params": params["critic"]}, f, action)

    def value_apply(self, params: Params, f: jax.Array) -> jax.Array:
        """Baseline values ``[...]`` from :meth:`features`."""
        return self.baseline_head.apply({"params": params["baseline"]}, f)

    def actor(self, params: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """:meth:`actor_apply` on observations: ``(mean, log_std)`` ``[..., A]``."""
        return self.actor_apply(params, self.features(params, obs))

    def q(self, params: Params, obs: jax.Array, action: jax.Array) -> jax.Array:
        """:meth:`q_apply` on observations: ``[..., num_q]``."""
        return self.q_apply(params, self.features(params, obs), action)

    def value(self, params: Params, obs: jax.Array) -> jax.Array:
        """:meth:`value_apply` on observations: ``[...]``."""
        return self.value_apply(params, self.features(params, obs))


def make_networks(config: NetworkConfig, action_dim: int) -> Networks:
    """Builds the torso and heads described by ``config`` for ``action_dim`` actions, for
    plain observations.

    Raises:
        ValueError: if ``action_dim`` is not a positive int, or ``config.goal_conditioned``
            (whose (state, goal) pairs ``jaxvis.networks.goal.make_agent_networks`` builds).
    """
    check_int("make_networks", "action_dim", action_dim, 1)
    if config.goal_conditioned:
        raise ValueError(
            "make_networks builds networks for plain observations; a goal_conditioned config "
            "takes (state, goal) pairs: use jaxvis.networks.goal.make_agent_networks"
        )
    torso = (
        VectorTorso(config.vector_hidden)
        if config.torso == "mlp"
        else FeatureNetwork(
            conv_filters=config.conv_filters,
            hidden=config.torso_hidden,
            attention=config.attention,
            arch=config.arch,
            spatial=config.attention_form == "spatial",
            norm=config.resolved_norm,
            frame_stack=config.frame_stack,
            lstm_units=config.lstm_units if config.use_lstm else 0,
            conv_chunk=config.conv_chunk,
            first_mark=config.first_obs_unscaled,
        )
    )
    actor = GaussianActorHead(
        action_dim=action_dim,
        hidden=config.actor_hidden,
        squash_mean=config.policy == "clipped_gaussian",
        action_bound=config.action_bound,
        log_std_init=config.log_std_init,
        # SAC's tanh-squashed policy gets the usual bounds; PPO/IPG keep the original's head.
        log_std_bounds=LOG_STD_BOUNDS if config.policy == "tanh_gaussian" else None,
    )
    critic = EnsembleQHead(
        config.num_q, config.q_state_hidden, config.q_action_hidden, config.q_hidden
    )
    return Networks(config, torso, actor, critic, ValueHead(config.value_hidden))
