"""Training configuration: TrainConfig with .env, .ppo and .net nested one level (SPEC §8).

Every field has a docstring (tyro turns them into --help) and ``__post_init__`` rejects bad values with
a ConfigError that names the field, the value and what is allowed. Named presets live in presets.py.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Annotated, Literal, get_args

import tyro

from gj_warp.config import EnvConfig, checks_are_deferred
from gj_warp.errors import ConfigError
from gj_warp.seeding import check_seed

Activation = Literal["tanh", "relu", "elu"]
EncoderLayout = Literal["direct", "space_to_depth"]
TruncationBootstrap = Literal["final_obs", "current_value", "none"]


def _number(owner: str, name: str, value, low=None, high=None, low_open=False, integer=False) -> None:
    """Raise ConfigError unless ``value`` is a (finite) number in the range [low, high] (or (low, high])."""
    label = f"{owner}.{name}"
    if integer and (isinstance(value, bool) or not isinstance(value, int)):
        raise ConfigError(f"{label} must be an integer, got {value!r}")
    if not integer and (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)):
        raise ConfigError(f"{label} must be a finite number, got {value!r}")
    if (low is not None and (value <= low if low_open else value < low)) or (high is not None and value > high):
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        raise ConfigError(f"{label} = {value!r} is out of range; allowed: {'(' if low_open else '['}{lo}, {hi}]")


def _choice(owner: str, name: str, value, choices) -> None:
    if value not in choices:
        raise ConfigError(f"{owner}.{name} = {value!r} is not allowed; choose one of {', '.join(map(repr, choices))}")


def _sizes(owner: str, name: str, value, allow_empty: bool) -> None:
    ok = isinstance(value, tuple) and all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value)
    if not ok or (not value and not allow_empty):
        need = "a tuple of positive layer widths" + ("" if allow_empty else " (at least one)")
        raise ConfigError(f"{owner}.{name} = {value!r} is not allowed; expected {need}")


@dataclass(frozen=True)
class PPOConfig:
    """The PPO algorithm (CleanRL's ppo_continuous_action; defaults follow the original's trainer where sensible)."""

    num_steps: int = 64
    """Rollout length T per env per iteration (the original's time horizon: 64)."""
    num_minibatches: int = 4
    """Minibatches per epoch; T·N (or the number of sequences, when recurrent) must divide by it."""
    update_epochs: int = 3
    """Passes over each rollout (the original: 3)."""
    gamma: float = 0.99
    """Discount factor γ."""
    gae_lambda: float = 0.95
    """GAE λ."""
    learning_rate: float = 3e-4
    """Adam learning rate at the start."""
    anneal: bool = True
    """Decay linearly over total_steps: lr → 0, clip → clip_coef_final, entropy → ent_coef_final (the original)."""
    clip_coef: float = 0.2
    """Surrogate clipping ε at the start."""
    clip_coef_final: float = 0.1
    """ε at the end of training when annealing."""
    ent_coef: float = 1e-3
    """Entropy bonus weight β at the start."""
    ent_coef_final: float = 1e-5
    """β at the end of training when annealing."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    clip_vloss: bool = True
    """Clip the value update to ±clip_coef around the rollout's value estimate."""
    norm_adv: bool = True
    """Normalise advantages per minibatch."""
    max_grad_norm: float = 0.5
    """Clip the global gradient norm to this (0 disables)."""
    adam_eps: float = 1e-5
    """Adam ε."""
    normalize_obs: bool = True
    """Running mean/variance normalisation of the network input (the original: on)."""
    obs_clip: float = 5.0
    """Normalised inputs are clipped to ±obs_clip (the original: 5)."""
    seq_len: int = 64
    """Sequence length of recurrent training (the original: 64); num_steps must be a multiple of it."""
    truncation_bootstrap: TruncationBootstrap = "final_obs"
    """Truncated episodes bootstrap from V(final_obs); or, cheaper for camera modes (no second encoding per
    step), from the value of the state before the truncating step ('current_value', as rl_games and the
    original's ML-Agents 0.3 do); or not at all ('none': the time limit ends the task, as in CleanRL)."""

    def __post_init__(self) -> None:
        if checks_are_deferred():
            return
        owner = "PPOConfig"
        for name in ("num_steps", "num_minibatches", "update_epochs", "seq_len"):
            _number(owner, name, getattr(self, name), 1, 1 << 20, integer=True)
        for name in ("gamma", "gae_lambda"):
            _number(owner, name, getattr(self, name), 0.0, 1.0)
        _number(owner, "learning_rate", self.learning_rate, 0.0, 1.0, low_open=True)
        for name in ("clip_coef", "clip_coef_final"):
            _number(owner, name, getattr(self, name), 0.0, 10.0, low_open=True)
        for name in ("ent_coef", "ent_coef_final", "vf_coef", "max_grad_norm"):
            _number(owner, name, getattr(self, name), 0.0, 1e3)
        _number(owner, "adam_eps", self.adam_eps, 0.0, 1.0, low_open=True)
        _number(owner, "obs_clip", self.obs_clip, 0.0, 1e6, low_open=True)
        _choice(owner, "truncation_bootstrap", self.truncation_bootstrap, ("final_obs", "current_value", "none"))
        for name in ("anneal", "clip_vloss", "norm_adv", "normalize_obs"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{owner}.{name} must be a bool, got {getattr(self, name)!r}")

    def schedule(self, iteration: int, num_iterations: int) -> tuple[float, float, float]:
        """(learning rate, clip ε, entropy β) of iteration 1..num_iterations: linear decay over the run when
        annealing."""
        if not self.anneal:
            return self.learning_rate, self.clip_coef, self.ent_coef
        frac = 1.0 - (iteration - 1.0) / num_iterations
        return (frac * self.learning_rate, self.clip_coef_final + frac * (self.clip_coef - self.clip_coef_final),
                self.ent_coef_final + frac * (self.ent_coef - self.ent_coef_final))


@dataclass(frozen=True)
class NetConfig:
    """Policy and value networks: separate, same shape; a Gaussian policy with a state-independent log σ."""

    hidden: tuple[int, ...] = (256, 256)
    """Widths of the hidden layers of each network's main branch (thesis: 3×512 vector, 3×2048 camera)."""
    bias: bool = True
    """Linear layers of the main branch have biases (thesis camera networks: no bias)."""
    activation: Activation = "tanh"
    """Nonlinearity of the hidden layers (thesis: tanh)."""
    speed_hidden: tuple[int, ...] = (64, 64)
    """camera_speed only: widths of the branch for the two speeds (thesis: 3×512), concatenated with the main one."""
    lstm_size: int = 0
    """Units of an LSTM after each network's hidden layers (thesis recurrent variants: 64); 0 = feed-forward."""
    init_log_std: float = 0.0
    """Initial log σ of the Gaussian policy."""
    encoder: str = "saev-small"
    """Camera modes: the frozen encoder, a name for gj_warp.sae.load_pretrained or a checkpoint path."""
    encoder_bf16: bool = False
    """Camera modes: run the frozen encoder's convolutions under bf16 autocast (its soft-argmax stays float32);
    the camera presets turn it on for CUDA (speed: BENCHMARKS.md sae-cuda)."""
    encoder_compile: bool = False
    """Camera modes: run the frozen encoder through torch.compile (each process compiles it on its first calls;
    needs a C++ compiler on the CPU, Triton on CUDA). Why each preset has it on or off: docs/presets.md."""
    encoder_fused_epilogue: bool = True
    """Camera modes, an eager bf16 encoder on CUDA with Triton: each convolution's bias and ELU as one Triton kernel
    (gj_warp/sae/epilogue.py), the same features bit for bit as ATen's separate passes, and faster (BENCHMARKS.md
    train-cuda-epilogue-*). Where Triton is missing, or the kernels fail or differ from ATen's, ATen's ops are kept."""
    encoder_layout: EncoderLayout = "direct"
    """Camera modes: how the frozen encoder runs its convolutions: 'direct', or 'space_to_depth' (the same function on
    2×2 pixel blocks, wider convolutions for tensor cores; gj_warp/sae/space_to_depth.py, needs an even image size)."""
    networks_bf16: bool = False
    """Run the policy's and the value network's hidden layers under bf16 autocast, wherever they run; their heads, the
    LSTM, the weights, the gradients and Adam stay float32. On in the GPU shape of the camera presets."""
    encoder_temperature_scale: float = 1.0
    """Camera modes, SAEV and Finn encoders: multiply the frozen encoder's soft-argmax temperature α (softmax(h/α))
    by this; 1 keeps the encoder as trained. Above 1 its maps spread, so its points move smoothly with the scene
    instead of jumping between pixels: saev-24's 10×10 maps trained nearly one-hot (α 0.18), and quick-camera
    learns better with them spread (the presets' docstring says what was measured)."""
    lstm_replay: Literal["fused", "stepwise"] = "fused"
    """How the recurrent update replays sequences: 'fused' (one torch.lstm call over the pieces between episode
    starts, whose count sets its shapes) or 'stepwise' (one LSTMCell call per step, static shapes, so that on CUDA
    the recurrent update can run as a captured graph, TrainConfig.update_graph)."""
    feature_stack: int = 1
    """Camera modes: frames of encoder features the networks see, the current one and feature_stack − 1 before it
    (gj_warp/ppo/observations.py); 1 = the current frame only. A camera-only policy sees its own motion only so."""
    feature_stack_stride: int = 1
    """With feature_stack > 1: steps between the stacked frames (at 60 steps a second a frame barely moves)."""

    def __post_init__(self) -> None:
        if checks_are_deferred():
            return
        owner = "NetConfig"
        _sizes(owner, "hidden", self.hidden, allow_empty=False)
        _sizes(owner, "speed_hidden", self.speed_hidden, allow_empty=False)
        _choice(owner, "activation", self.activation, ("tanh", "relu", "elu"))
        _choice(owner, "encoder_layout", self.encoder_layout, get_args(EncoderLayout))
        _number(owner, "lstm_size", self.lstm_size, 0, 1 << 14, integer=True)
        _number(owner, "init_log_std", self.init_log_std, -5.0, 2.0)
        _number(owner, "encoder_temperature_scale", self.encoder_temperature_scale, 0.0, 1000.0, low_open=True)
        _choice(owner, "lstm_replay", self.lstm_replay, ("fused", "stepwise"))
        _number(owner, "feature_stack", self.feature_stack, 1, 16, integer=True)
        _number(owner, "feature_stack_stride", self.feature_stack_stride, 1, 60, integer=True)
        for name in ("bias", "encoder_bf16", "encoder_compile", "encoder_fused_epilogue", "networks_bf16"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{owner}.{name} must be a bool, got {getattr(self, name)!r}")
        if not isinstance(self.encoder, str) or not self.encoder:
            raise ConfigError(f"{owner}.encoder must be a pretrained encoder name or a path, got {self.encoder!r}")

    @property
    def recurrent(self) -> bool:
        """Whether the networks carry an LSTM state."""
        return self.lstm_size > 0

    @property
    def encoder_settings(self):
        """The encoder_* fields as one gj_warp.sae.transform.EncoderSettings, passed whole to the frozen encoder."""
        from gj_warp.sae.transform import EncoderSettings

        return EncoderSettings(bf16=self.encoder_bf16, compile=self.encoder_compile,
                               temperature_scale=self.encoder_temperature_scale, layout=self.encoder_layout,
                               fused_epilogue=self.encoder_fused_epilogue)


@dataclass(frozen=True)
class TrainConfig:
    """One PPO training run: the environment batch, the algorithm, the networks and the run's bookkeeping."""

    env: Annotated[EnvConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=EnvConfig)
    """The environments (their fields are top-level flags: --num-envs, --obs-mode, ...)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """The algorithm."""
    net: NetConfig = field(default_factory=NetConfig)
    """The networks."""
    preset: str = "custom"
    """Name of the preset this config came from (recorded with the results)."""
    total_steps: int = 1_000_000
    """Environment steps to train for (summed over envs); rounded down to whole iterations. With --resume it may
    be raised above the saved run's (never lowered) to extend the run: with anneal, lr, clip and entropy then
    follow the decay over the new total from the resumed iteration on, so they jump up to where the longer
    schedule stands there and decay to their final values at the new end (unchanged, resume stays exact)."""
    seed: int = 0
    """Seed of the env resets, the network initialisation, action noise and minibatch order: any non-negative int
    (above 2**31 folded by a hash where a consumer takes fewer bits, gj_warp/seeding.py)."""
    device: str = "cpu"
    """Device of the env, networks and rollout storage ('cpu', 'cuda', 'cuda:0', ...)."""
    tf32: bool = True
    """On CUDA, let float32 matrix products use TF32 tensor cores (10-bit mantissa, float32 range): several
    times faster for the 3×2048 camera networks, and PPO's noisy gradients do not need more precision."""
    update_graph: bool = True
    """Run each PPO minibatch's forward, loss, backward, gradient norms and clip as one captured CUDA graph where it
    can (``captures_update``; elsewhere the same function runs eagerly): the same weights bit for bit
    (tests/test_ppo_cuda_graph.py), launched by one host call instead of a few hundred. Adam's step stays eager."""
    rollout_graph: bool = True
    """Run each rollout step, from the network input through the policy, the env's step and its camera frames to the
    next network input, as one captured CUDA graph where it can (``captures_rollout`` and an env with step_on_device);
    the same actions and weights as the eager step, bit for bit (tests/test_rollout_graph.py). The truncation
    bootstrap of the few envs the plan lists and the episode recorder stay eager around it."""
    out: str = ""
    """Run directory (checkpoint, metrics.jsonl, learning_curve.png); default runs/<preset>-seed<seed>."""
    resume: str = ""
    """Continue the run saved in this directory exactly where its last checkpoint stopped."""
    overwrite: bool = False
    """Start over in a run directory that already holds a run: remove its checkpoint.pt, best.pt, metrics.jsonl,
    learning_curve.png and episode logs first (without it, or --resume, training there is refused)."""
    checkpoint_every: int = 10
    """Write the checkpoint every this many iterations (and always at the end)."""
    best_every: int = 20
    """Every this many iterations, and at the end, run the policy deterministically for one episode in each of
    best_episodes envs and keep best.pt, the checkpoint that joined most often (ties: higher mean return);
    0 = off. Why: gj_warp/ppo/best.py."""
    best_episodes: int = 128
    """Episodes (one per env) of each of those evaluations."""
    best_seed: int = 20191
    """Seed of their starts (the same every time; not scripts/evaluate.py's 12345)."""
    stop_after_iterations: int = 0
    """Stop (with a checkpoint) once this many iterations are done in total; 0 = train to total_steps."""
    time_limit_s: float = 0.0
    """Stop (with a checkpoint) after this much wall time in this process; 0 = no limit."""
    log_episodes: int = 0
    """Record the episodes of the first K envs (ids 0..K-1: K envs, not K episodes) to <out>/episodes.mcap, in
    logging windows; 0 = off. A window opens at the start of every log_every-th iteration and closes at the end
    of the first iteration by which each of the K envs has finished an episode that began inside it, so per
    env it holds the rest of the episode in progress when it opened (from its current step), one or more whole
    episodes, and the episode in progress when it closed (written as unfinished)."""
    log_every: int = 10
    """With log_episodes: a logging window opens at iterations 1, 1 + log_every, 1 + 2·log_every, ... (unless the
    previous one is still open)."""
    tensorboard: bool = False
    """Also write TensorBoard scalars (needs the optional tensorboard package)."""
    cpu_threads: int = 1
    """On the CPU, torch's intra-op threads (0 = torch's default). One is fastest for these small networks
    and never oversubscribes a shared machine (measured: 2 threads ran 5-50× slower on a busy 2-core CPU)."""
    progress: bool = True
    """Show a tqdm progress bar."""
    record: bool = False
    """At the end, write the run's summary into section train-<preset> of RESULTS.md."""
    distributed: bool = False
    """Data-parallel over the processes of a torchrun job (NCCL, one GPU each; gloo on the CPU): num_envs is
    per process, total_steps counts the steps of all (see gj_warp.ppo.distributed)."""
    distributed_timeout_s: float = 300.0
    """With distributed: a process waiting longer than this for the others in a collective ends the job."""

    def __post_init__(self) -> None:
        if checks_are_deferred():
            return
        owner = "TrainConfig"
        _number(owner, "total_steps", self.total_steps, 1, 1 << 50, integer=True)
        for name in ("seed", "best_seed"):  # any non-negative int, as gymnasium takes (gj_warp/seeding.py)
            object.__setattr__(self, name, check_seed(getattr(self, name), f"{owner}.{name}"))
        _number(owner, "best_episodes", self.best_episodes, 1, 1 << 20, integer=True)
        for name in ("checkpoint_every", "log_every"):
            _number(owner, name, getattr(self, name), 1, 1 << 30, integer=True)
        for name in ("stop_after_iterations", "log_episodes", "cpu_threads", "best_every"):
            _number(owner, name, getattr(self, name), 0, 1 << 30, integer=True)
        _number(owner, "time_limit_s", self.time_limit_s, 0.0, 1e9)
        _number(owner, "distributed_timeout_s", self.distributed_timeout_s, 1.0, 86400.0)
        for name in ("distributed", "tf32", "update_graph", "rollout_graph", "overwrite"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{owner}.{name} must be a bool, got {getattr(self, name)!r}")
        if self.overwrite and self.resume:
            raise ConfigError(f"TrainConfig.overwrite = True starts over, TrainConfig.resume = {self.resume!r} continues; "
                              "choose one")
        if not isinstance(self.device, str) or not (self.device == "cpu" or self.device.startswith("cuda")):
            raise ConfigError(f"TrainConfig.device = {self.device!r} is not allowed; expected 'cpu' or 'cuda[:i]'")
        if self.log_episodes > self.env.num_envs:
            raise ConfigError(
                f"TrainConfig.log_episodes = {self.log_episodes} is out of range; allowed: [0, num_envs={self.env.num_envs}]"
            )
        if self.net.recurrent and self.ppo.num_steps % self.ppo.seq_len:
            raise ConfigError(
                f"PPOConfig.num_steps = {self.ppo.num_steps} is not allowed with an LSTM; "
                f"expected a multiple of seq_len = {self.ppo.seq_len}"
            )
        if self.net.feature_stack > 1 and self.ppo.truncation_bootstrap == "final_obs":
            # the history already holds the next episode's first frame when the bootstrap would read the final one
            raise ConfigError(f"NetConfig.feature_stack = {self.net.feature_stack} needs PPOConfig.truncation_bootstrap "
                              "= 'current_value' or 'none'; 'final_obs' would stack the final frame on the next "
                              "episode's")
        units = self.num_sequences if self.net.recurrent else self.batch_size
        if units % self.ppo.num_minibatches:
            what = "sequences (num_envs·num_steps/seq_len)" if self.net.recurrent else "samples (num_envs·num_steps)"
            raise ConfigError(
                f"PPOConfig.num_minibatches = {self.ppo.num_minibatches} does not divide the {units} {what}; "
                f"choose a divisor of {units}"
            )
        if self.num_iterations < 1:
            raise ConfigError(
                f"TrainConfig.total_steps = {self.total_steps} is less than one iteration "
                f"(num_envs·num_steps = {self.batch_size}); allowed: >= {self.batch_size}"
            )

    @property
    def batch_size(self) -> int:
        """Samples per iteration, T·N."""
        return self.ppo.num_steps * self.env.num_envs

    @property
    def captures_update(self) -> bool:
        """Whether the update runs as CUDA graphs: update_graph, on CUDA, in one process, feed-forward or replaying its
        LSTM stepwise (the fused replay's shapes depend on where episodes start)."""
        return (self.update_graph and self.device.startswith("cuda") and not self.distributed
                and (not self.net.recurrent or self.net.lstm_replay == "stepwise"))

    @property
    def captures_rollout(self) -> bool:
        """Whether rollout steps run as a CUDA graph (given an env with step_on_device): rollout_graph, on CUDA, in one
        process (feed-forward or recurrent: a step's shapes are the same every step)."""
        return self.rollout_graph and self.device.startswith("cuda") and not self.distributed

    @property
    def num_sequences(self) -> int:
        """Recurrent training: sequences of seq_len steps per iteration."""
        return self.batch_size // self.ppo.seq_len

    @property
    def num_iterations(self) -> int:
        """Rollout-and-update iterations: total_steps // (T·N)."""
        return self.total_steps // self.batch_size

    @property
    def run_dir(self) -> str:
        """Where the run writes its files."""
        return self.out or f"runs/{self.preset}-seed{self.seed}"

    def replace(self, **changes) -> "TrainConfig":
        """A copy with some top-level fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def config_to_dict(cfg: TrainConfig) -> dict:
    """A JSON-ready dict of the config (tuples become lists)."""
    return dataclasses.asdict(cfg)


def config_from_dict(data: dict) -> TrainConfig:
    """The TrainConfig saved by config_to_dict (also from JSON); ConfigError when it does not fit."""
    try:
        env = EnvConfig(**data["env"])
        ppo = PPOConfig(**data["ppo"])
        net_fields = dict(data["net"])
        for name in ("hidden", "speed_hidden"):
            net_fields[name] = tuple(net_fields[name])
        net = NetConfig(**net_fields)
        top = {k: v for k, v in data.items() if k not in ("env", "ppo", "net")}
        return TrainConfig(env=env, ppo=ppo, net=net, **top)
    except (KeyError, TypeError) as err:
        raise ConfigError(f"saved training config does not fit TrainConfig: {err}") from err
