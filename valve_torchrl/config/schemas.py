"""Config schemas: one dataclass per config group option and per app (values live in ``conf/``).

``store.register`` stores each group's schema in Hydra's ConfigStore as ``<group>/base_<group>``
(the group's YAML options extend it) and each app's as ``base_<app>``. Entry points convert the
composed ``DictConfig`` with ``OmegaConf.to_object`` (``valve_torchrl.entry``), so library code
receives these dataclasses, never a ``DictConfig``. Physical defaults come from
``plant.nominal.NOMINAL``, the one place that holds the paper's nominal plant.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from valve_torchrl.plant.nominal import NOMINAL

__all__ = [
    "ALGO_SCHEMAS", "ActionConfig", "ActorConfig", "AgentConfig", "AlgoConfig", "AnalysisConfig", "CAPSConfig",
    "CapaciConfig", "CriticConfig", "CurriculumConfig", "DDPGAlgoConfig", "SACAlgoConfig", "TD3AlgoConfig",
    "EnvConfig", "EstimationConfig", "EvaluateConfig", "ExplorationConfig", "FrontierBoundsConfig",
    "FrontierConfig", "FrontierGridConfig", "FrontierSpecConfig", "GaussianConfig", "GradeConfig",
    "LoggerConfig", "MetricsConfig", "ModelOrderConfig", "NoiseConfig", "ObsConfig", "OpenLoopConfig", "PIDConfig",
    "PRBSConfig", "PlantConfig", "PolicyControllerConfig", "ReferenceConfig", "ReportConfig", "RewardConfig",
    "SimConfig", "StabilityConfig", "StageConfig", "TrainConfig", "TrainLoopConfig", "TunedPIConfig",
    "VibrationConfig", "ValveConfig",
]


# ----------------------------------------------------------------------------- schemas
@dataclass
class PlantConfig:
    """The process; ``kind`` is a name of ``plant.process.PROCESSES``."""

    name: str = "foptd"
    kind: str = "foptd"
    k: float = NOMINAL.k  # flow per % open
    T: float = NOMINAL.T  # s
    L: float = NOMINAL.L  # s


@dataclass
class ValveConfig:
    """Stiction parameters, % of travel (``conf/valve/from_grade.yaml``: nominal x ``grade.friction``).

    ``clip`` and ``boundary`` are the two readings of the valve model (``plant.valve``): the
    paper's (clip to [0, 100], the boundary sticks) and the author's Simulink function's
    (``reading=author_code``: no clip, position 0 at exactly ``|u - x| = fS``).
    """

    fS: float = NOMINAL.fS
    fD: float = NOMINAL.fD
    clip: bool = True  # clip command and position to the travel [0, 100] %
    boundary: str = "stick"  # at |u - x| == fS: stick (the paper's reading) | zero (the author's function)


@dataclass
class GradeConfig:
    """A Graded-Learning stage: delay and friction as a fraction of nominal."""

    name: str = "VI"
    L: float = 2.5  # s
    friction: float = 1.0  # fS, fD as a fraction of the nominal NOMINAL.fS, NOMINAL.fD
    episodes: int = 2000  # the paper's training budget for this stage


@dataclass
class SimConfig:
    dt: float = 0.1  # simulator step h, s
    duration: float = 2000.0  # s
    y0: float | None = None  # initial flow; None: at rest at the reference's first value
    segment_steps: int = 50_000  # steps simulated per segment (bounds memory on long runs)
    trace_dt: float | None = None  # trace.csv row spacing, s; None: every simulator step
    device: str = "cpu"  # cpu | cuda | auto


@dataclass
class GaussianConfig:
    mean: float = 0.0
    sigma: float = 0.0
    rate_hz: float | None = 1.0  # sample-and-hold rate; None: every simulator step


@dataclass
class VibrationConfig:
    amplitudes: list[float] = field(default_factory=lambda: [1.0])
    f_min_hz: float = 30.0
    f_max_hz: float = 100.0


@dataclass
class NoiseConfig:
    name: str = "none"
    reference: GaussianConfig | None = None
    plant_input: GaussianConfig | None = None
    plant_output: GaussianConfig | None = None
    vibration: VibrationConfig | None = None


@dataclass
class ReferenceConfig:
    """Piecewise-constant (``steps``) or piecewise-linear (``linear``) through (times, values)."""

    name: str = "constant"
    kind: str = "steps"
    times: list[float] = field(default_factory=lambda: [0.0])
    values: list[float] = field(default_factory=lambda: [100.0])
    scale: float = 1.0


@dataclass
class MetricsConfig:
    step_response: bool = False  # compute overshoot, settling and rise time (single-step runs)


@dataclass
class PIDConfig:
    name: str = "pid"
    kind: str = "pid"  # a name of controllers.CONTROLLERS (which holds each kind's schema and builder)
    Kp: float = 0.3631
    Ki: float = 0.0045
    Kd: float = -1.72
    N: float = 0.0114
    dt: float = 0.1
    saturate: bool = False
    anti_windup: bool = True
    u_min: float = 0.0
    u_max: float = 100.0


@dataclass
class OpenLoopConfig:
    name: str = "open_loop"
    kind: str = "open_loop"
    u: float = 50.0  # % open
    dt: float = 0.1


@dataclass
class PolicyControllerConfig:
    name: str = "ddpg"
    kind: str = "policy"
    path: str | None = None  # policy.pt (TorchScript)
    dt: float | None = None  # None: the sample time stored in the policy file


@dataclass
class CapaciConfig(PIDConfig):
    name: str = "capaci"
    kind: str = "capaci"
    fS_hat: float = NOMINAL.fS  # friction estimates, %
    fD_hat: float = NOMINAL.fD
    k_hat: float = NOMINAL.k  # process-gain estimate for x_ss = r / k_hat
    a: float = 1.5  # first move = a * fS_hat (a > 1 so the valve surely slips)
    rest_window_s: float = 20.0  # the loop is at rest when y moved less than rest_tol over this
    rest_tol: float = 0.05
    e_tol: float = 0.5  # compensate only if |e| exceeds this at rest
    release_tol: float = 2.0  # return to PID when |r change| or |e| exceeds this


# --------------------------------------------------- tuned PI controllers (issue 13, baselines)
@dataclass
class TunedPIConfig:
    """A PI tuned by a rule from the plant's FOPTD model (``controllers.tuning``).

    ``k``, ``T``, ``L`` and ``plant_kind`` follow the plant config (``${plant.k}``, ...), so changing
    the plant changes the gains. ``tau_c`` (s) is SIMC's closed-loop time constant or lambda
    tuning's lambda; ``null`` takes the rule's default; amigo and ziegler_nichols have none.
    """

    name: str = "pi_simc"
    kind: str = "tuned_pi"
    rule: str = "simc"  # simc | lambda | amigo | ziegler_nichols
    tau_c: float | None = None
    plant_kind: str = "foptd"
    k: float = NOMINAL.k
    T: float = NOMINAL.T
    L: float = NOMINAL.L
    N: float = 0.0114  # derivative filter of the underlying PID (unused: Kd = 0)
    dt: float = 0.1
    saturate: bool = False
    anti_windup: bool = True
    u_min: float = 0.0
    u_max: float = 100.0


@dataclass
class RewardConfig:
    """Reward family (SPEC section 2) and its TorchRL scaling transform.

    ``discrete``: 10 if ``|e| < delta`` else -1; ``hybrid``: ``1/(|e| + lam)`` (max 10 at
    ``lam = 0.1``); ``continuous`` (reading): the dense cost ``-|e| / e_scale``; ``hybrid_max``:
    ``1/max(|e|, lam)`` (the author's Compute Rewards subsystem). Every family ends the episode
    when the flow leaves ``[min_flow, max_flow]`` (``y <= min_flow`` with ``stop_at_min``, else
    ``y < min_flow``; ``y > max_flow``), where the reward is ``penalty`` (``penalty_adds``: the
    in-range reward plus ``penalty``, as the author's ``Add2`` block does).
    """

    name: str = "hybrid"
    kind: str = "hybrid"  # a name of envs.rewards.REWARDS
    delta: float = 1.0  # flow units
    lam: float = 0.1  # flow units
    e_scale: float = 10.0  # flow units
    penalty: float = -100.0
    max_flow: float = 200.0  # reading: the paper's Max_Flow is not given (the author's files: 120)
    min_flow: float = 0.0
    stop_at_min: bool = True  # y == min_flow also stops (SPEC: y <= 0); false: only y < min_flow (the author's)
    penalty_adds: bool = False  # the stop step's reward: penalty (SPEC) | in-range reward + penalty (the author's)
    scale: float = 1.0  # RewardScaling(scale=...) after the env
    clip: list[float] | None = None  # RewardClipping(low, high) instead, e.g. [0, 1]
    # An error dead band (issue 15, README "Studies"), flow units: every family sees
    # max(|e| - deadband, 0) instead of |e|, so the reward is flat (its maximum) while the flow is
    # within the band and there is nothing to gain by moving a sticky valve there. 0: off (today's
    # reward bit for bit).
    deadband: float = 0.0
    # Wear costs, subtracted every agent step (0: off, today's reward bit for bit), counted as
    # plant.metrics counts them over the step's simulator steps: reward -= travel_weight x the
    # valve travel (%), reversal_weight x the valve reversals, command_weight x |u_t - u_{t-1}| (%).
    travel_weight: float = 0.0
    reversal_weight: float = 0.0
    command_weight: float = 0.0
    # A travel budget instead of a fixed price (training.dual, README "Studies", issue 15): null (off,
    # today's behaviour bit for bit) or the budget in % of valve travel per agent step, the mean over
    # an agent's frames of one collection round. With a budget, travel_weight is the Lagrange
    # multiplier's initial value lambda_0, and after every round lambda <- max(0, lambda + eta (mean
    # travel per step - budget)), eta = travel_dual_lr (weight per %/step of excess).
    travel_budget: float | None = None
    # 1e-3: the fixed weights that moved the screen's agents lie at 0.01-0.03 (README "Studies"), and an
    # agent of obs=history spends about 0.8 %/step against budgets of 0.14-0.54 %/step (the calibration),
    # so an excess of 0.5 %/step raises lambda by 5e-4 a round: from 0 to the best fixed weight, 0.01,
    # in about 20 rounds (1,000 episodes at env.num_envs=50, an eighth of a curriculum at budget_scale=1):
    # slow beside the critic, which must learn the price it sees before the price moves on (a faster
    # dual step makes lambda overshoot and oscillate, the known failure of plain Lagrangian RL).
    travel_dual_lr: float = 1e-3


@dataclass
class EnvConfig:
    """The training env (``envs.ValveEnv`` + ``envs.make_env``)."""

    num_envs: int = 50  # parallel envs in one batched ValveEnv (episodes run in rounds of num_envs)
    episode_steps: int = 150  # Tf = 150 s at agent.dt = 1 s
    reference_base: float = 20.0  # reset draws base + randint(1..reference_high) + U(0, 1)
    reference_high: int = 80
    # Fixed ObservationNorm of (y, e, int e), from the physics (see envs/transforms.py).
    obs_loc: list[float] = field(default_factory=lambda: [60.0, 0.0, 0.0])
    obs_scale: list[float] = field(default_factory=lambda: [25.0, 25.0, 1000.0])
    device: str = "cpu"
    # The two readings of the paper (README "Two readings of the paper"); defaults: the paper's text.
    reset: str = "rest"  # rest (at rest at the drawn flow) | output_bias (the drawn flow as a permanent bias)
    command_map: str = "affine"  # affine (u = 50 (a + 1), a in [-1, 1]) | identity (u = a, in %)
    obs_norm: bool = True  # the fixed ObservationNorm (obs_loc, obs_scale); false: raw observations
    error_integral: str = "continuous"  # continuous (every simulator step) | euler (forward Euler at agent.dt)


@dataclass
class ObsConfig:
    """What the policy observes (``controllers.observation``): ``(y, e, int e)`` and the kind's entries."""

    name: str = "paper"
    kind: str = "paper"  # a name of controllers.observation.OBSERVATIONS
    k: int | None = None  # history: the last k pairs (y, u); null for the other kinds


@dataclass
class ActionConfig:
    """How the actor's action becomes the valve command (``controllers.actions``)."""

    name: str = "absolute"
    kind: str = "absolute"  # a name of controllers.actions.ACTIONS
    delta_max: float | None = None  # incremental, residual_pi: % of travel per agent step
    tau_c: float | None = None  # residual_pi: the SIMC PI's closed-loop time constant, s (null: tight, = L)


@dataclass
class ActorConfig:
    hidden: list[int] = field(default_factory=lambda: [3])  # the paper: FC(3) -> tanh -> FC(1) -> tanh
    activation: str = "tanh"
    head: str = "tanh"  # output head, a name of agents.ddpg.ACTOR_HEADS: tanh (bounded to the spec) | linear


@dataclass
class CriticConfig:
    state_cells: list[int] = field(default_factory=lambda: [50, 25])
    action_cells: int = 25


@dataclass
class CAPSConfig:
    """CAPS smoothness terms in the actor loss (Mysore et al. 2021); all 0: off, the loss unchanged.

    ``lambda_t ||pi(s_t) - pi(s_{t+1})||_2`` and ``lambda_s ||pi(s) - pi(s~)||_2``, with
    ``s~ ~ N(s, sigma_s^2)`` in the actor's (normalised) observation space and ``pi`` the
    deterministic action in [-1, 1] (``agents.caps``).
    """

    lambda_t: float = 0.0  # temporal weight
    lambda_s: float = 0.0  # spatial weight
    sigma_s: float = 0.0  # std of the spatial perturbation, normalised observation units


@dataclass
class AgentConfig:
    """Networks and training settings shared by the algorithms (the paper's DDPG table, ``agent=ddpg_paper``).

    The algorithm itself (its loss and what only it needs) is the ``algo=`` group (``AlgoConfig``).
    """

    name: str = "ddpg_paper"
    dt: float = 1.0  # agent sample time Ts, s
    actor: ActorConfig = field(default_factory=ActorConfig)
    critic: CriticConfig = field(default_factory=CriticConfig)
    gamma: float = 0.9
    batch_size: int = 64
    lr_actor: float = 1e-4
    lr_critic: float = 1e-3
    tau: float = 1e-3
    buffer_size: int = 1_000_000
    grad_clip: float = 1.0  # gradient-norm clipping, per network
    utd: float = 0.25  # gradient updates per collected frame
    collect_steps: int = 10  # agent steps of every env per collector batch (updates follow each batch)
    warmup_frames: int = 0  # random-action frames before the policy acts (MATLAB: none)
    compile: bool = True  # torch.compile the loss forward and backward
    # Private-API fast paths of the update (agents.fast_path); false: the public equivalents
    # (Adam.step, SoftUpdate, rb.sample per update, default compile guards), same numbers.
    fast_path: bool = True
    # The replay sampler, built by hydra.utils.instantiate (a torchrl.data Sampler), e.g.
    # {_target_: torchrl.data.PrioritizedSampler, max_capacity: ${agent.buffer_size}, alpha: 0.6, beta: 0.4}
    sampler: Any = field(default_factory=lambda: {"_target_": "torchrl.data.RandomSampler"})
    caps: CAPSConfig = field(default_factory=CAPSConfig)


@dataclass
class AlgoConfig:
    """The algorithm (``algo=``): its TorchRL loss and its update (``agents.builder.ALGORITHMS``).

    ``name`` is the registry key. Each option has its own schema, a subclass of this one stored
    as ``algo/base_<name>``, so a key of another algorithm (``algo=ddpg algo.policy_delay=3``) is
    refused when Hydra composes the config.
    """

    name: str = "ddpg"


@dataclass
class DDPGAlgoConfig(AlgoConfig):
    """The paper's DDPG (``DDPGLoss``): nothing beyond the shared ``agent=`` settings."""

    name: str = "ddpg"


@dataclass
class TD3AlgoConfig(AlgoConfig):
    """TD3 (Fujimoto et al. 2018) on ``TD3Loss``: twin critics, target smoothing, delayed actor."""

    name: str = "td3"
    policy_noise: float = 0.2  # target policy smoothing: std of N(0, sigma), action units ([-1, 1] = the travel)
    noise_clip: float = 0.5  # the smoothing noise is clipped to [-noise_clip, noise_clip], action units
    policy_delay: int = 2  # the actor and the targets step on every policy_delay-th update (the loop does it)
    loss_function: str = "l2"  # the critics' TD loss (TorchRL's distance_loss: l2 | l1 | smooth_l1)


@dataclass
class SACAlgoConfig(AlgoConfig):
    """SAC (Haarnoja et al. 2018, v2: no value network) on ``SACLoss``, a ``TanhNormal`` actor."""

    name: str = "sac"
    alpha_init: float = 1.0  # initial entropy temperature
    fixed_alpha: bool = False  # true: alpha stays alpha_init; false: tuned to target_entropy
    target_entropy: float | None = None  # None: -dim(action) = -1 (TorchRL's "auto")
    lr_alpha: float = 3e-4  # Adam learning rate of log(alpha)
    loss_function: str = "l2"  # the critics' TD loss (TorchRL's distance_loss: l2 | l1 | smooth_l1)


#: ``algo=`` option -> its schema (stored as ``algo/base_<name>``).
ALGO_SCHEMAS = {"ddpg": DDPGAlgoConfig, "td3": TD3AlgoConfig, "sac": SACAlgoConfig}


@dataclass
class ExplorationConfig:
    """MATLAB-form exploration noise (SPEC section 2)."""

    name: str = "ou"
    kind: str = "ou"  # a name of agents.ddpg.EXPLORATION (ou | gaussian | none)
    sigma_pct: float = 1.5  # sigma_0 in % of the action's span (0.03 in action units; under action=incremental|residual_pi, x delta_max/50 % of command)
    theta: float = 0.15  # OU mean reversion, 1/s
    decay: float = 1e-5  # sigma_{k+1} = sigma_k (1 - decay), per agent step


@dataclass
class LoggerConfig:
    name: str = "csv"
    kind: str = "csv"  # a name of training.loggers.LOGGERS (csv | wandb | none)
    project: str = "valve_torchrl"


@dataclass
class StageConfig:
    grade: str = "VI"  # a grade option (conf/grade/<name>.yaml), composed by the train app
    episodes: int = 2000
    promote_at: float | None = None  # end the stage early at this 50-episode mean return


@dataclass
class CurriculumConfig:
    """Stages trained in order, each warm-started from the previous stage's checkpoint.

    ``stages: null`` trains the single stage ``grade=`` for ``grade.episodes``.
    """

    name: str = "single"
    stages: list[StageConfig] | None = None
    budget_scale: float = 1.0  # scales every stage's episodes (quick runs)
    carry_replay: bool = False  # keep the replay buffer across stages (MATLAB starts it fresh)
    promote_window: int = 50  # episodes in the promotion rule's running mean


@dataclass
class TrainLoopConfig:
    episodes: int | None = None  # None: the stage's budget
    checkpoint_every: int = 100  # episodes
    validate_every: int = 50  # episodes
    validation_y0: float = 30.0  # the fixed validation scenario: a step on the stage's plant
    validation_r: float = 70.0
    validation_duration: float = 300.0  # s
    progress: bool = True  # tqdm bar
    # Which agent a stage keeps as its policy.pt (training.keep): last | first_above (the author's
    # toolbox options: the first agent whose running mean return over keep_window episodes reaches
    # keep_at; the stage stops once it reaches keep_stop_at).
    keep: str = "last"
    keep_at: float = 700.0  # SAVE_AGENT_THRESHOLD
    keep_stop_at: float | None = 730.0  # STOP_TRAINING; null: no stop
    keep_window: int = 50  # ScoreAveragingWindowLength, episodes
    # N agents in one process (training.agents): seeds seed .. seed + agents - 1, each laid out
    # as its own run; with axes, every value of the axis over those seeds (values x agents).
    agents: int = 1
    # Batchable axes: key -> one value per point, e.g. ++train.axes={reward.scale:[0.1,1,10]} (the
    # ++: Hydra adds keys to this dict only so); every list the same length (zipped), of numbers
    # (Any: OmegaConf's List[float] refuses ints; training.plan.agent_points checks them).
    # Keys: training.plan.BATCHABLE.
    axes: dict[str, Any] = field(default_factory=dict)
    # How stacked agents multiply: per_agent (each agent's own matrix product, bit-identical to
    # its separate run) | batched (one batched product per layer: faster, rounds differently).
    agents_matmul: str = "per_agent"


@dataclass
class TrainConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)
    valve: ValveConfig = field(default_factory=ValveConfig)
    grade: GradeConfig = field(default_factory=GradeConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    obs: ObsConfig = field(default_factory=ObsConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)  # ddpg; the algo= options are its subclasses
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    train: TrainLoopConfig = field(default_factory=TrainLoopConfig)
    reading: str = "paper_text"  # the reading= option that set the keys (README "Two readings of the paper")
    seed: int = 0
    resume: bool = False
    init_from: str | None = None  # warm start from another stage's checkpoint.pt
    threads: int | None = 1  # torch intra-op threads; None: the cores the run or job gets (train.job_threads)


@dataclass
class EvaluateConfig:
    experiment: str = "adhoc"
    plant: PlantConfig = field(default_factory=PlantConfig)
    valve: ValveConfig = field(default_factory=ValveConfig)
    grade: GradeConfig = field(default_factory=GradeConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    controller: Any = None
    controllers: list[str] | None = None  # run several controller options side by side
    policy: str | None = None  # policy.pt for controller=ddpg
    cases: dict[str, list[str]] = field(default_factory=dict)  # case -> ["dotted.key=value", ...]
    reading: str = "paper_text"  # the reading= option (its valve keys; README "Two readings of the paper")
    seed: int = 0
    resume: bool = False  # skip a finished job, redo an unfinished one (apps.run_evaluation_job)
    figures: bool = True
    zooms: list[list[float]] = field(default_factory=list)  # [t0, t1] windows for zoomed panels


_STABILITY_BENCHMARK_TIMES = [0.0, 200.0, 400.0, 600.0, 800.0, 1000.0, 1200.0, 1400.0, 1600.0, 1800.0]
_STABILITY_BENCHMARK_VALUES = [50.0, 80.0, 60.0, 90.0, 40.0, 70.0, 30.0, 85.0, 55.0, 75.0]


# ------------------------------------------------------------------- stability app schemas
@dataclass
class PRBSConfig:
    """Seeded random-level staircase (``excitation=prbs``): flow levels and dwell times.

    Levels are uniform in ``[low, high]`` (flow units); each is held for a whole number of
    ``estimation.sample_dt`` in ``[min_dwell, max_dwell]`` s, so every switch lands on a sample
    instant; the last level holds to the end of the record and is at least ``min_dwell`` long.
    """

    low: float = 30.0
    high: float = 90.0
    min_dwell: float = 50.0  # s
    max_dwell: float = 250.0  # s
    start: float | None = 50.0  # first level (the loop starts at rest there); None: random
    seed: int | None = None  # None: the run's ``seed``


@dataclass
class ModelOrderConfig:
    """Structure of one estimated model: ``n_zeros``/``n_poles`` and a known input delay (s)."""

    n_poles: int = 3
    n_zeros: int = 2
    iodelay: float = 0.0


@dataclass
class EstimationConfig:
    sample_dt: float = 1.0  # s, the agent rate; a whole multiple of sim.dt
    method: str = "oe"  # oe (SRIVC then output error) | srivc (see tfest.estimate_tf)
    detrend: str = "initial"  # initial (the record starts at rest) | none
    initial_state: str = "zero"  # zero (at rest before the record) | estimate | auto (tfest.estimate_tf)
    controller: ModelOrderConfig = field(default_factory=ModelOrderConfig)  # C: e -> u
    plant: ModelOrderConfig = field(default_factory=ModelOrderConfig)  # P = V G: u -> y


@dataclass
class AnalysisConfig:
    pade_order: int = 6  # Pade order of an iodelay inside the loop
    integrator_tol: float = 0.1  # snap real poles with |p| < tol / record length (rad/s) to 0
    step_duration: float | None = None  # closed-loop step horizon, s; None: python-control's


def _benchmark_reference() -> ReferenceConfig:
    return ReferenceConfig(name="benchmark", times=list(_STABILITY_BENCHMARK_TIMES), values=list(_STABILITY_BENCHMARK_VALUES))


def _benchmark_noise() -> NoiseConfig:
    return NoiseConfig(name="benchmark", reference=GaussianConfig(mean=0.0, sigma=0.01, rate_hz=1.0))


@dataclass
class StabilityConfig:
    """The stability app's config (``conf/stability.yaml``)."""

    plant: PlantConfig = field(default_factory=PlantConfig)
    valve: ValveConfig = field(default_factory=ValveConfig)
    grade: GradeConfig = field(default_factory=GradeConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    noise: NoiseConfig = field(default_factory=_benchmark_noise)
    reference: ReferenceConfig = field(default_factory=_benchmark_reference)
    controller: Any = None
    policy: str | None = None  # policy.pt for controller=ddpg
    excitation: str = "reference"  # reference (the reference group) | prbs (the prbs block)
    prbs: PRBSConfig = field(default_factory=PRBSConfig)
    estimation: EstimationConfig = field(default_factory=EstimationConfig)
    analysis: AnalysisConfig = field(default_factory=AnalysisConfig)
    reading: str = "paper_text"  # the reading= option (its valve keys; README "Two readings of the paper")
    seed: int = 0
    figures: bool = True
    resume: bool = False  # skip a finished analysis, redo an unfinished one (apps.run_stability_job)




# ---------------------------------------------------------------------- report app schema
@dataclass
class ReportConfig:
    """The report app's config (``conf/report.yaml``).

    ``reproduce_dir`` (or None) is the run to report; ``seeds_dir`` (or None) a seeds study whose
    aggregate is built first into ``<seeds_dir>/aggregate/`` (``reporting.aggregate``, from the
    evaluations on disk) and embedded; ``experiments`` (None: every one evaluated) the
    experiments it summarises.
    """

    reproduce_dir: str | None = "runs/reproduce"
    seeds_dir: str | None = None
    sweep_dir: str | None = None  # any train multirun: its table and plot into <sweep_dir>/aggregate/
    study_dir: str | None = None  # a study (make study-<name>): its aggregate into <study_dir>/aggregate/
    out_md: str | None = None  # None: <reproduce_dir>/report.md
    out_html: str | None = None  # None: <reproduce_dir>/report.html
    experiments: list[str] | None = None  # the seeds aggregate's experiments; None: all on disk




# --------------------------------------------------------- frontier app schema (issue 13)
@dataclass
class FrontierGridConfig:
    """Lists whose Cartesian product is the parameter set (each key used by its family only)."""

    Kp: list[float] = field(default_factory=list)  # % per flow unit
    Ki: list[float] = field(default_factory=list)  # % per flow unit per s
    Kd: list[float] = field(default_factory=list)  # % s per flow unit (family pid)
    tau_c: list[float] = field(default_factory=list)  # s (family simc)


@dataclass
class FrontierBoundsConfig:
    """``[low, high]`` per parameter for ``frontier.samples``; Kp, Ki and tau_c sampled in log space."""

    Kp: list[float] = field(default_factory=lambda: [0.05, 20.0])
    Ki: list[float] = field(default_factory=lambda: [1e-4, 0.5])
    Kd: list[float] = field(default_factory=lambda: [-5.0, 5.0])
    tau_c: list[float] = field(default_factory=lambda: [0.5, 500.0])


@dataclass
class FrontierSpecConfig:
    family: str = "pi"  # pi (Kp, Ki) | pid (Kp, Ki, Kd) | simc (tau_c)
    grid: FrontierGridConfig = field(default_factory=FrontierGridConfig)
    samples: int | None = None  # N scrambled-Sobol members within bounds instead of the grid
    bounds: FrontierBoundsConfig = field(default_factory=FrontierBoundsConfig)
    N: float = 0.0114  # the members' derivative filter, 1/s (the paper's PID's)
    simc_tau_c: list[float] = field(default_factory=list)  # the SIMC family overlaid as named, s
    named: list[str] = field(default_factory=lambda: ["pid", "capaci"])  # controller options overlaid
    max_elements: int = 4_000_000  # batch x segment steps held at once (memory bound)


@dataclass
class FrontierConfig:
    """The frontier app's config (``conf/frontier.yaml``)."""

    experiment: str = "adhoc"
    plant: PlantConfig = field(default_factory=PlantConfig)
    valve: ValveConfig = field(default_factory=ValveConfig)
    grade: GradeConfig = field(default_factory=GradeConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    frontier: FrontierSpecConfig = field(default_factory=FrontierSpecConfig)
    policies: list[str] = field(default_factory=list)  # policy.pt files overlaid, each its own marker
    cases: dict[str, list[str]] = field(default_factory=dict)  # multi-case experiments are refused
    zooms: list[list[float]] = field(default_factory=list)  # unused (the experiments set them)
    reading: str = "paper_text"  # the reading= option (its valve keys; README "Two readings of the paper")
    seed: int = 0
    figures: bool = True
    threads: int | None = 1  # torch intra-op threads for the run; None: torch's default
