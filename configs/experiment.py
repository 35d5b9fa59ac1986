"""The typed, frozen configuration of one training run.

An :class:`ExperimentConfig` is built from a YAML preset (see :mod:`configs.loader`) and validated
completely before any work starts: unknown keys, wrong types, unknown choices (activation, boundary norm,
method), a game parameter the game does not know, a schedule that does not reach its end within
``trainer.max_steps``, and inconsistent sizes are all ``ValueError`` naming the field and the fix.
:func:`configs.budget.scale_to_steps` rescales every step-indexed field of a config to another length.

Sections:

* ``game``: registry name and constructor parameters (``types``, ``penalty``, ...); ``toy`` is the paper's
  1-D example (:class:`games.toy.Toy1D`).
* ``network``: width, number of activated layers, activation, SIREN frequency, output scale ``s`` (the
  network predicts ``s V``), and how one network serves both players (``swap`` or ``two_head``).
* ``method``: one of ``supervised``, ``self_supervised``, ``hybrid``, ``value_hardening``, ``pontryagin`` with its loss
  normalisers (each term is a *sum* over points divided by its normaliser, as in the reference), its
  boundary norm, phase boundary (hybrid) and hardening schedule (value hardening).
* ``data``: ground-truth dataset, validation split (by trajectory), point counts per step, time window,
  and optionally residual-adaptive collocation (``data.adaptive``, off by default).
* ``optimiser``: Adam with a learning-rate schedule, optional gradient clipping.
* ``trainer``: steps, seed, validation / checkpoint / logging cadence, accelerator, CPU threads, and
  ``reproducible`` (the same weights on any x86-64 CPU, :mod:`training.reproducible`).

Counting convention: a "point" is one joint state ``(t, x_1, x_2)``. With the swap network each point
gives two network rows (ego 1 and ego 2), so the reference's "61 000 per player (122 k)" is
``collocation_points: 61000``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from configs.schedules import Frozen, Schedule, TimeWindow

ACTIVATION_NAMES = ("tanh", "relu", "sine", "gelu")
TOY_GAME = "toy"
#: the hint of a schedule that no longer fits: shortening a preset is one option, not five overrides
RESCALE = "to shorten a whole preset, leave trainer.max_steps alone and pass --steps N: every schedule is rescaled"


class GameConfig(Frozen):
    name: str
    params: dict[str, Any] = Field(default_factory=dict)

    def build(self):
        """The game object (a :class:`games.base.DifferentialGame`, or :class:`games.toy.Toy1D` for ``toy``)."""
        params = {k: tuple(v) if isinstance(v, list) else v for k, v in self.params.items()}
        if self.name == TOY_GAME:
            import dataclasses

            from games.toy import Toy1D

            known = {f.name for f in dataclasses.fields(Toy1D)}
            unknown = sorted(set(params) - known)
            if unknown:
                raise ValueError(f"game.params.{unknown[0]}: unknown for toy; known: {sorted(known)}")
            return Toy1D(**params)
        from games.registry import make_game

        return make_game(self.name, **params)


class NetworkConfig(Frozen):
    width: int = Field(default=64, gt=0)
    #: activated layers: the reference's in->64 plus 3 x 64->64 (its "num_hidden_layers = 3") is depth 4
    depth: int = Field(default=4, gt=0)
    activation: Literal["tanh", "relu", "sine", "gelu"] = "tanh"
    #: SIREN frequency: the sine layers compute sin(omega_0 z)
    sine_omega_0: float = Field(default=30.0, gt=0)
    #: a learnable slope per activated layer, sigma(n a z) with a = 1/n at the start; this is n (None: fixed slope)
    slope_scale: float | None = Field(default=None, gt=0)
    #: the network predicts s*V (and s*costate); every control and every reported value divides by s
    output_scale: float = Field(default=1.0, gt=0)
    #: "swap": one scalar network, player 2's value is V(t, x_2, x_1) (the paper's way; right only for
    #: swap-symmetric games); "two_head": one network on (t, x_1, x_2) with an output per player
    players: Literal["swap", "two_head"] = "swap"


# ----------------------------------------------------------------------------- methods
class SupervisedNormalisers(Frozen):
    value: Schedule
    costate: Schedule


class PhysicsNormalisers(Frozen):
    boundary: Schedule
    hji: Schedule


class HybridNormalisers(Frozen):
    value: Schedule
    costate: Schedule
    boundary: Schedule
    hji: Schedule


class SupervisedMethod(Frozen):
    """SL: value and costate errors on ground-truth points, every step."""

    name: Literal["supervised"]
    normalisers: SupervisedNormalisers


class SelfSupervisedMethod(Frozen):
    """SSL: terminal (Dirichlet) error plus HJI residual on collocation points from the time window."""

    name: Literal["self_supervised"]
    normalisers: PhysicsNormalisers
    boundary_norm: Literal["l1", "l2"] = "l1"


class HybridMethod(Frozen):
    """HL: SL for ``supervised_steps``, then SL plus the SSL terms."""

    name: Literal["hybrid"]
    normalisers: HybridNormalisers
    boundary_norm: Literal["l1", "l2"] = "l2"
    #: phase boundary: steps [0, supervised_steps) are SL only
    supervised_steps: int = Field(ge=0)


class ValueHardeningMethod(Frozen):
    """VH: SSL whose collision-penalty shape gamma follows ``hardening_gamma``."""

    name: Literal["value_hardening"]
    normalisers: PhysicsNormalisers
    boundary_norm: Literal["l1", "l2"] = "l1"
    hardening_gamma: Schedule


class RolloutNormalisers(Frozen):
    costate_rollout: Schedule
    value_rollout: Schedule
    #: the HJI terms on collocation points (``loss_hji``, ``loss_boundary``): both given or neither
    hji: Schedule | None = None
    boundary: Schedule | None = None
    #: the terminal costate ``dV(T)/dx = -dc/dx`` of the pre-training phase (``loss_boundary_costate``)
    boundary_costate: Schedule | None = None
    #: with the costate head: the value gradient against the head's costate (``loss_costate_consistency``)
    costate_consistency: Schedule | None = None


class PontryaginMethod(Frozen):
    """PR: no ground truth; the network's gradients against backward Pontryagin rollouts along its own
    closed-loop trajectories (modules/pontryagin.py)."""

    name: Literal["pontryagin"]
    normalisers: RolloutNormalisers
    #: starts of the closed-loop rollouts per step, drawn uniformly in ``start_domain``
    rollout_starts: int = Field(default=64, gt=0)
    #: steps of each rollout over the horizon (dt = T / rollout_steps)
    rollout_steps: int = Field(default=30, gt=1)
    #: the game domain the starts are drawn in
    start_domain: str = "gt"
    #: the penalty shape of the running loss the backward costate and value feel; None = the game's own
    rollout_gamma: float | None = Field(default=None, gt=0)
    #: share of each step's starts re-drawn where the rollout loss was largest (0: all uniform); the rest are new
    resample_share: float = Field(default=0.0, ge=0, lt=1)
    #: how many past starts (with their last loss) the re-drawn ones are chosen from
    resample_pool: int = Field(default=1024, gt=0)
    #: the norm of the terminal value error (``loss_boundary``, with the HJI terms or the pre-training)
    boundary_norm: Literal["l1", "l2"] = "l1"
    #: re-draw by HJI residual instead: at each refresh the current starts whose residual (at the start time) is at
    #: or above their mean are kept, the rest replaced by new uniform ones
    residual_resample: bool = False
    #: gradient steps each set of rollouts and its targets is fitted for before new ones are drawn (1: every step)
    target_refresh_steps: int = Field(default=1, ge=1)
    #: steps [0, pretrain_steps): the terminal value and costate alone, on the collocation points at t = T
    pretrain_steps: int = Field(default=0, ge=0)
    #: a separate costate network drives the rollouts and is fitted to the costate targets; the value's gradient
    #: is fitted to it (normaliser ``costate_consistency``); closed-loop evaluation still acts on the value's gradient
    costate_head: bool = False

    @property
    def hji(self) -> bool:
        """Whether the HJI terms on collocation points are on."""
        return self.normalisers.hji is not None

    @model_validator(mode="after")
    def _ingredients(self):
        given = self.normalisers
        if given.hji is not None and given.boundary is None:
            raise ValueError("method.normalisers: the HJI terms need both hji and boundary (the terminal value)")
        if self.pretrain_steps and (given.boundary is None or given.boundary_costate is None):
            raise ValueError("method.pretrain_steps: the pre-training fits the terminal value and costate; set "
                             "method.normalisers.boundary and method.normalisers.boundary_costate")
        if self.costate_head and given.costate_consistency is None:
            raise ValueError("method.costate_head: the value's gradient is fitted to the head's costate; set "
                             "method.normalisers.costate_consistency (e.g. 4)")
        unused = [(term, what) for term, on, what in (
            ("boundary", given.hji is not None or self.pretrain_steps, "the HJI terms' or the pre-training's "
             "terminal value; turn those on"),
            ("boundary_costate", self.pretrain_steps, "the pre-training's terminal costate; set "
             "method.pretrain_steps"),
            ("costate_consistency", self.costate_head, "the value gradient against the costate head; set "
             "method.costate_head=true")) if getattr(given, term) is not None and not on]
        if unused:
            term, what = unused[0]
            raise ValueError(f"method.normalisers.{term}: no term uses it (it weighs {what}) or remove it")
        if self.residual_resample and self.resample_share > 0:
            raise ValueError("method.residual_resample: re-drawing by HJI residual replaces re-drawing by loss; set "
                             "method.resample_share=0 or method.residual_resample=false")
        return self


Method = Annotated[
    SupervisedMethod | SelfSupervisedMethod | HybridMethod | ValueHardeningMethod | PontryaginMethod,
    Field(discriminator="name"),
]


def uses_supervised(method) -> bool:
    return method.name in ("supervised", "hybrid")


def uses_collocation(method) -> bool:
    if method.name == "pontryagin":  # only with its HJI terms or its terminal pre-training
        return method.hji or method.pretrain_steps > 0
    return method.name != "supervised"


def uses_rollouts(method) -> bool:
    return method.name == "pontryagin"


# -------------------------------------------------------------------------------- data
#: torch.multinomial draws from at most 2**24 categories
MAX_POOL_POINTS = 2**24


class AdaptiveConfig(Frozen):
    """Residual-adaptive collocation (:mod:`datamodules.adaptive`): ``share`` of each step's non-terminal
    collocation points come from a pool of ``pool_points`` candidates (uniform in X_HJ x the time window when
    the pool is built) drawn with probability proportional to ``|HJI residual| ** power`` under the current
    network; the pool is rebuilt on the first step of every ``refresh_steps`` block that draws collocation
    points. The rest of the batch stays uniform; the terminal points are unchanged."""

    #: share of the non-terminal collocation points drawn from the pool (0 = the uniform batches exactly)
    share: float = Field(ge=0.0, le=1.0)
    #: candidates in the pool, scored in chunks on the training device
    pool_points: int = Field(default=20000, gt=0, le=MAX_POOL_POINTS)
    #: the pool is rebuilt at steps k * refresh_steps (the first step of each block that draws collocation);
    #: not rescaled by --steps (it trades scoring cost against staleness, not a schedule's shape)
    refresh_steps: int = Field(default=100, gt=0)
    #: draw probability proportional to residual ** power (0: uniform over the pool)
    power: float = Field(default=1.0, ge=0.0)


class DataConfig(Frozen):
    #: a `nashlab generate` dataset directory (train and, unless validation_dataset is set, validation)
    dataset: str | None = None
    #: a separate dataset used only for validation; when set, all of ``dataset`` trains
    validation_dataset: str | None = None
    #: share of ``dataset``'s trajectories held out for validation (whole trajectories, never single points);
    #: used when no validation_dataset is given
    validation_share: float = Field(default=0.1, ge=0.0, lt=1.0)
    #: use only the first N trajectories of ``dataset`` (by trajectory id, before the validation split): what an
    #: equal-budget comparison's supervised methods can afford; None = all of them
    max_trajectories: int | None = Field(default=None, gt=0)
    #: ground-truth points per step; None = all of them every step (the reference's full batch)
    supervised_batch: int | None = Field(default=None, gt=0)
    #: collocation points per step, uniform in X_HJ x [0, window * T]
    collocation_points: int = Field(default=0, ge=0)
    #: of those, how many are pinned at the terminal time t = T (time to go 0); the reference pins 1000
    terminal_points: int = Field(default=0, ge=0)
    time_window: TimeWindow = TimeWindow()
    #: fixed collocation points (full window) on which validation reports HJI residual statistics
    validation_collocation_points: int = Field(default=4096, ge=0)
    #: residual-adaptive collocation; None (the default) = every collocation point uniform
    adaptive: AdaptiveConfig | None = None

    @model_validator(mode="after")
    def _sizes(self):
        if self.terminal_points > self.collocation_points:
            raise ValueError(f"data.terminal_points: {self.terminal_points} exceeds data.collocation_points "
                             f"{self.collocation_points}; lower it or raise collocation_points")
        return self


# ---------------------------------------------------------------------- optimiser/trainer
class OptimiserConfig(Frozen):
    name: Literal["adam"] = "adam"
    learning_rate: Schedule = Field(default=2e-5, validate_default=True)
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = Field(default=1e-8, gt=0)
    weight_decay: float = Field(default=0.0, ge=0)
    #: clip the global gradient norm to this value; None = no clipping (the reference)
    gradient_clip_norm: float | None = Field(default=None, gt=0)


class TrainerConfig(Frozen):
    max_steps: int = Field(gt=0)
    seed: int = 0
    validate_every_steps: int = Field(default=1000, gt=0)
    checkpoint_every_steps: int = Field(default=1000, gt=0)
    log_every_steps: int = Field(default=50, gt=0)
    accelerator: Literal["auto", "cpu", "gpu"] = "auto"
    #: intra-op CPU threads for the run (torch.set_num_threads); None = torch's default (all cores). On a
    #: shared or small machine 1 can be much faster than 2: idle OpenMP threads spin against other work
    cpu_threads: int | None = Field(default=None, gt=0)
    #: keep every periodic checkpoint (``step-N.ckpt``), not only the newest: to evaluate a run along its
    #: schedule (VH at the end of each gamma level: ``bench/vh_levels.py``); each is a full checkpoint
    keep_checkpoints: bool = False
    #: bit-identical weights for the same config and seed on any x86-64 CPU (:mod:`training.reproducible`):
    #: torch's baseline CPU kernels (ATEN_CPU_CAPABILITY=default), MKL's COMPATIBLE code path, deterministic
    #: algorithms, a fixed thread count (cpu_threads, else 1); trains on the CPU. Slower (docs/learning.md)
    reproducible: bool = False
    #: the schedule clock: stretches ``[step, schedule_step, schedule_steps, steps]``, each from global ``step``
    #: (where the schedules stand at ``schedule_step``) spreading ``schedule_steps`` schedule steps evenly over
    #: ``steps`` global steps, until the next stretch begins; the last ends at ``[max_steps, schedule end]``.
    #: Every step-indexed schedule (phases, time window, learning rate, normalisers, hardening) is read at
    #: :meth:`schedule_step`. Empty (the default): the identity. A wall-clock budget's re-plan in flight
    #: (:func:`configs.budget.stretch_rest`) appends a stretch, so the steps already trained read as they did
    schedule_clock: tuple[tuple[int, int, int, int], ...] = ()

    @model_validator(mode="after")
    def _continuous_clock(self):
        previous = None  # the identity before the first stretch
        for stretch in self.schedule_clock:
            start, at, ahead, steps = stretch
            if previous is not None:
                if not previous[0] < start <= previous[0] + previous[3]:
                    raise ValueError(f"trainer.schedule_clock: stretch {list(stretch)} must start after the one "
                                     f"before ({list(previous)}) and no later than its end")
                here = previous[1] + (start - previous[0]) * previous[2] // previous[3]
            elif start < 1:
                raise ValueError(f"trainer.schedule_clock: stretch {list(stretch)} starts at step {start}; "
                                 "a stretch starts after step 0")
            else:
                here = start
            if at != here or ahead < 1 or steps < 1:
                raise ValueError(f"trainer.schedule_clock: stretch {list(stretch)} must start where the clock "
                                 f"stands at step {start} (schedule step {here}) and span at least one step")
            previous = stretch
        if previous is not None and previous[0] + previous[3] != self.max_steps:
            raise ValueError(f"trainer.schedule_clock: the last stretch ends at step {previous[0] + previous[3]}, "
                             f"not at trainer.max_steps = {self.max_steps}; make them agree")
        return self

    @property
    def schedule_steps(self) -> int:
        """The length of the schedules: ``max_steps`` without a clock, the last stretch's end with one."""
        if not self.schedule_clock:
            return self.max_steps
        _, at, ahead, _ = self.schedule_clock[-1]
        return at + ahead

    def schedule_step(self, step: int) -> int:
        """The step every schedule is read at when the run is at global ``step`` (:attr:`schedule_clock`)."""
        current = None
        for stretch in self.schedule_clock:
            if step < stretch[0]:
                break
            current = stretch
        if current is None:
            return step
        start, at, ahead, steps = current
        if step >= start + steps:  # past the end (a final validation): one for one
            return at + ahead + step - start - steps
        return at + (step - start) * ahead // steps

    @model_validator(mode="after")
    def _reproducible_on_cpu(self):
        if self.reproducible and self.accelerator == "gpu":
            raise ValueError("trainer.reproducible: pins the CPU's kernels and trains on the CPU; set "
                             "trainer.accelerator=cpu (or auto), or trainer.reproducible=false to train on the GPU")
        return self


# ---------------------------------------------------------------------------- experiment
class ExperimentConfig(Frozen):
    name: str = "custom"
    description: str = ""
    game: GameConfig
    network: NetworkConfig = NetworkConfig()
    method: Method
    data: DataConfig = DataConfig()
    optimiser: OptimiserConfig = OptimiserConfig()
    trainer: TrainerConfig

    def schedules(self) -> dict[str, Any]:
        """Every step-dependent quantity of this run, by its config path."""
        out = {"optimiser.learning_rate": self.optimiser.learning_rate}
        for term, schedule in self.method.normalisers:
            if schedule is not None:  # an optional term that is off
                out[f"method.normalisers.{term}"] = schedule
        if uses_collocation(self.method):
            out["data.time_window"] = self.data.time_window
        if self.method.name == "value_hardening":
            out["method.hardening_gamma"] = self.method.hardening_gamma
        return out

    @model_validator(mode="after")
    def _consistent(self):
        try:
            game = self.game.build()
        except (ValueError, TypeError) as exc:  # unknown game, parameter or type
            raise ValueError(f"game ({self.game.name}): {exc}") from None
        # with a schedule clock the schedules run over its schedule steps, not the global ones
        max_steps = self.trainer.schedule_steps
        length = "the schedule clock's end" if self.trainer.schedule_clock else "trainer.max_steps"
        for path, schedule in self.schedules().items():
            end = schedule.end_step
            if end is not None and end > max_steps:
                raise ValueError(f"{path}: the schedule reaches its end at step {end}, after {length} = "
                                 f"{max_steps}; raise trainer.max_steps to {end} or shorten the schedule ({RESCALE})")
        method = self.method
        if method.name == "pontryagin" and method.pretrain_steps >= max_steps:
            raise ValueError(f"method.pretrain_steps: {method.pretrain_steps} leaves no rollout phase before "
                             f"{length} = {max_steps}; lower it or raise trainer.max_steps ({RESCALE})")
        if method.name == "hybrid" and method.supervised_steps >= max_steps:
            raise ValueError(f"method.supervised_steps: {method.supervised_steps} leaves no hybrid phase before "
                             f"{length} = {max_steps}; lower it or raise trainer.max_steps ({RESCALE})")
        if uses_collocation(method) and self.data.collocation_points == 0:
            raise ValueError(f"data.collocation_points: {method.name} needs collocation points; set it > 0")
        if not uses_collocation(method) and self.data.collocation_points > 0:
            raise ValueError(f"data.collocation_points: {method.name} uses none; set it to 0")
        if not uses_collocation(method) and self.data.adaptive is not None:
            raise ValueError(f"data.adaptive: {method.name} draws no collocation points to adapt; remove it "
                             "(data.adaptive=null)")
        if uses_rollouts(method):
            if self.game.name == TOY_GAME:
                raise ValueError("method.name: pontryagin needs a differential game (the toy has no dynamics)")
            if method.start_domain not in game.domains:
                raise ValueError(f"method.start_domain: {method.start_domain!r} is not a domain of {self.game.name}; "
                                 f"choose one of {sorted(game.domains)}")
        if self.game.name == TOY_GAME:
            if self.network.players != "swap":
                raise ValueError("network.players: the toy has a single value; leave it at 'swap'")
        elif self.network.players == "swap" and game.player_dims[0] != game.player_dims[1]:
            raise ValueError(f"network.players: 'swap' needs equal player state sizes, {self.game.name} has "
                             f"{game.player_dims}; use 'two_head'")
        return self
