"""``ValveEnv``: the valve loop as a batched TorchRL environment, on the shared loop engine.

Each agent step holds the valve command for ``agent_dt / sim_dt`` simulator steps of the same
``LoopEngine`` the evaluation uses (no second copy of the physics), then observes

    observation = (y, e, int e, ...)   flow, error against the reference the agent sees, and the
                                       error integral run every simulator step (physical units),
                                       then the ``obs=`` kind's entries (``controllers.observation``)

built by the same ``Observer`` that ``controllers.PolicyController`` uses at evaluation time. The
action is a tanh output ``a`` in [-1, 1] (outside it, clipped; NaN is an error), and the
``action=`` kind's ``ActionMap`` (``controllers.actions``) makes it the command: ``absolute``,
the paper's ``u = 50 (a + 1)`` % open; ``incremental``, ``u_{t-1} + delta_max a``; ``residual_pi``,
a SIMC PI plus ``delta_max a``. The observer and the map come from one ``PolicyIO``
(``controllers.policy_io``), which ``policy.pt`` declares. ``command_map="identity"`` (the
author's model) makes the action the command in % itself, with the spec of ``envs.commands``:
it is ``action=absolute``'s map (``ActionMap.pct``), and the other kinds refuse it.

The reward is the ``reward=`` family of the seen error (``envs.rewards``), minus the wear costs
``reward.travel_weight`` x the valve travel over the step (%), ``reward.reversal_weight`` x its
valve reversals and ``reward.command_weight`` x ``|u_t - u_{t-1}|`` (%), counted by
``plant.metrics.WearCounter`` from the step's simulator steps exactly as the evaluation's metrics
count them (an episode's costs sum to ``compute_metrics`` of its trace). The costs are paid on
every step, the terminal one too (where the out-of-range penalty replaces the tracking reward).
With any weight set, or ``reward.travel_budget``, the step's ``valve_travel``, ``valve_reversals``
and ``command_change`` are also in the tensordict; with all weights 0 and no budget (the default)
nothing of this runs. The travel price may be set per env between steps (``set_travel_weight``: the
budget's multiplier, ``training.dual``, or each agent's own weight in a stack).

At reset (all envs, or those in the ``_reset`` mask) the reference and the initial flow are drawn
independently as the author's reset function does, ``20 + randint(1..80) + U(0, 1)``, and the loop
starts at rest at that flow (``reset="rest"``, the paper's reading). ``reset="output_bias"`` is the
author's Simulink model instead: the drawn flow is the ``Bias`` of a block after the process and
its delay, so the loop starts from a zero state (valve, delay line, process and error integral at
0) at ``y = bias``, and the bias stays for the episode (``LoopEngine.reset_biased``). Each env may
have its own delay and friction (several grades in one batch); they, the reference and the valve
position are in the tensordict, so rollouts describe themselves. Seeding uses a private
``torch.Generator``, never the global RNG's stream (``seed=None`` alone draws the generator's seed
from it, once; training always passes a seed).

``error_integral="euler"`` observes the author's Discrete-Time Integrator (forward Euler at the
agent's sample time, ``int_e[k] = Ts sum_{j<k} e[j]``) instead of the integral run every
simulator step.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from valve_torchrl.config import RewardConfig
from valve_torchrl.controllers.base import HeldCommand
from valve_torchrl.controllers.policy_io import PolicyIO
from valve_torchrl.envs.commands import (
    COMMAND_MAPS,
    action_to_command,
    check_action_map,
    command_to_action,
)
from valve_torchrl.envs.rewards import reward
from valve_torchrl.plant.loop import LoopEngine, Plant, steps_per
from valve_torchrl.plant.metrics import WearCounter
from valve_torchrl.plant.nominal import NOMINAL
from valve_torchrl.plant.signals import Disturbances, random_levels
from valve_torchrl.plant.valve import TRAVEL_MAX
from valve_torchrl.registry import Registry

__all__ = ["ENV_RESETS", "ERROR_INTEGRALS", "WEAR_KEYS", "ValveEnv", "action_to_command", "command_to_action"]

#: The per-step wear entries (with any wear weight set): travel %, reversals, |du| %.
WEAR_KEYS = ("valve_travel", "valve_reversals", "command_change")

#: ``env.reset`` -> the engine's reset at the drawn flow (``rest``) or under it as a bias (``output_bias``).
ENV_RESETS: Registry = Registry("env.reset")
ENV_RESETS.add("rest", LoopEngine.reset)
ENV_RESETS.add("output_bias", LoopEngine.reset_biased)

#: ``env.error_integral``: the observed error integral, run every simulator step (``continuous``,
#: Simulink's continuous Integrator) or forward Euler at the agent's sample time (``euler``, the
#: author's Discrete-Time Integrator).
ERROR_INTEGRALS: Registry = Registry("env.error_integral")
ERROR_INTEGRALS.add("continuous", "continuous")
ERROR_INTEGRALS.add("euler", "euler")


class ValveEnv(EnvBase):
    """Batched valve loop (see module docstring).

    Parameters
    ----------
    batch_size : sequence of int
        ``(B,)``, ``B >= 1``.
    L, f_s, f_d, k : float or sequence of B floats
        Delay (s), static and dynamic friction (%), process gain; per env if sequences.
    T : float
        Process time constant, s (shared).
    plant_kind : str
        ``foptd`` | ``perturbation`` | ``foptd_perturbed``.
    sim_dt, agent_dt : float
        Simulator step and agent sample time, s; ``agent_dt`` a multiple of ``sim_dt``.
    episode_steps : int
        Agent steps per episode (truncation), 150 = the paper's Tf of 150 s.
    reward_cfg : RewardConfig, optional
        Reward family; the default is the hybrid reward.
    disturbances : Disturbances, optional
        Noise placements (``noise=`` group), drawn per episode from the env's generator.
    io : PolicyIO, optional
        The observation kind and the action map (``obs=``, ``action=``); the default is the
        paper's ``(y, e, int e)`` and absolute action.
    reset : str
        ``rest`` | ``output_bias`` (``ENV_RESETS``; module docstring).
    command_map : str
        ``affine`` | ``identity`` (``envs.commands.COMMAND_MAPS``): the action spec and the command.
    valve_clip : bool
        Whether the valve clips to its travel (``valve.clip``); also bounds the ``identity`` map's spec.
    valve_boundary : str
        ``stick`` | ``zero`` at ``|u - x| = fS`` (``valve.boundary``).
    error_integral : str
        ``continuous`` | ``euler`` (``ERROR_INTEGRALS``; module docstring).
    """

    batch_locked = True

    def __init__(
        self,
        batch_size: Sequence[int] = (1,),
        *,
        L=NOMINAL.L,
        f_s=NOMINAL.fS,
        f_d=NOMINAL.fD,
        k=NOMINAL.k,
        T: float = NOMINAL.T,
        plant_kind: str = "foptd",
        sim_dt: float = 0.1,
        agent_dt: float = 1.0,
        episode_steps: int = 150,
        reward_cfg: RewardConfig | None = None,
        disturbances: Disturbances | None = None,
        reference_base: float = 20.0,
        reference_high: int = 80,
        device: torch.device | str | None = "cpu",
        seed: int | None = None,
        io: PolicyIO | None = None,
        reset: str = "rest",
        command_map: str = "affine",
        valve_clip: bool = True,
        valve_boundary: str = "stick",
        error_integral: str = "continuous",
    ):
        batch_size = torch.Size(batch_size)
        if len(batch_size) != 1 or batch_size[0] < 1:
            raise ValueError(f"batch_size must be (B,) with B >= 1, got {tuple(batch_size)}")
        super().__init__(device=device, batch_size=batch_size)
        B = batch_size[0]
        for key, value in (("L", L), ("f_s", f_s), ("f_d", f_d), ("k", k)):
            v = torch.as_tensor(value, dtype=torch.float64)
            if v.numel() not in (1, B):
                raise ValueError(f"{key} must be a scalar or have one value per env (B = {B}), got {v.numel()}")
            if torch.isnan(v).any() or (key != "k" and (v < 0).any()) or (key == "k" and (v <= 0).any()):
                raise ValueError(f"{key} must be {'> 0' if key == 'k' else '>= 0'} (got {v.tolist()})")
        if (torch.as_tensor(f_d) > torch.as_tensor(f_s)).any():
            raise ValueError(f"f_d must be <= f_s (got f_s={f_s}, f_d={f_d})")
        if not T > 0:
            raise ValueError(f"T must be > 0 s, got {T}")
        if not sim_dt > 0:
            raise ValueError(f"sim_dt must be > 0 s, got {sim_dt}")
        if int(episode_steps) < 1:
            raise ValueError(f"episode_steps must be >= 1, got {episode_steps}")
        self.sim_dt, self.agent_dt = float(sim_dt), float(agent_dt)
        self.substeps = steps_per(agent_dt, sim_dt, "agent.dt")
        self.episode_steps = int(episode_steps)
        self.reward_cfg = reward_cfg or RewardConfig()
        self.io = io or PolicyIO()
        check_action_map(self.io.action_kind, command_map)
        self.observer, self.action_map = self.io.observer(), self.io.action_map()
        rc = self.reward_cfg
        self._wear_weights = (rc.travel_weight, rc.reversal_weight, rc.command_weight)
        zeros = torch.zeros(B, dtype=torch.float64, device=self.device)
        # A travel budget counts the travel even at lambda_0 = 0: the training loop's multiplier reads it
        wear_on = any(self._wear_weights) or rc.travel_budget is not None
        self._wear = WearCounter(zeros, zeros) if wear_on else None  # reset at every reset
        # (3,): every env alike; (B, 3) once set_travel_weight gives each env its own travel price
        self._wear_row = torch.tensor(self._wear_weights, dtype=torch.float64, device=self.device)
        self.disturbances = disturbances or Disturbances()
        self.reference_base, self.reference_high = float(reference_base), int(reference_high)
        self._engine_reset = ENV_RESETS.get(reset)
        self.reset_mode = reset
        self.command_map = COMMAND_MAPS.get(command_map)(valve_clip)
        self.action_map.bind_command_map(self.command_map)  # action=absolute's p(a) is the command map
        self._euler = ERROR_INTEGRALS.get(error_integral) == "euler"
        self.plant = Plant.build(plant_kind, k, T, L, f_s, f_d, sim_dt, B, device=self.device, clip=valve_clip,
                                 boundary=valve_boundary)
        self.params = torch.stack(
            [torch.as_tensor(v, dtype=torch.float64).expand(B) for v in (L, f_s, f_d)], -1
        ).to(self.device, torch.float32)
        self.command = HeldCommand(agent_dt)
        self.engine = LoopEngine(self.plant, self.command, sim_dt, max_chunk=self.substeps)
        # The highest flow a clipping valve holds at rest, per env (gain x 100 %): a drawn rest flow
        # above it (a plant of gain below about 1.01, as plant=loop_perturbation's unit gain) would
        # put the valve past its travel (the default FOPTD's 382 caps none of the draws, 21-101)
        self._rest_cap = self.plant.dc_gain() * TRAVEL_MAX if valve_clip and reset == "rest" else None
        n_noise = self.episode_steps * self.substeps + 1
        self._noise_len = n_noise
        self._drawn: dict[str, torch.Tensor] = {}
        self._drawn_all = False  # True once a full reset has drawn every env's episode
        self.reference = torch.zeros(B, dtype=torch.float64, device=self.device)
        self.t_step = torch.zeros(B, dtype=torch.int64, device=self.device)  # agent steps this episode
        self._seen_now: dict[str, torch.Tensor] = {}
        if self._euler:  # the forward-Euler error integral, (B,) float64
            self._seen_now["int_e"] = torch.zeros(B, dtype=torch.float64, device=self.device)
        self._wear_trace = self._wear is not None
        self._wear_hold = self.plant.boundary != "stick"  # the hold can move the valve: record every step
        self._make_spec()
        self._set_seed(seed)

    def set_travel_weight(self, weight, envs: slice | None = None) -> None:
        """Price the valve travel at ``weight`` per % of travel from the next step on.

        The travel budget's multiplier (``training.dual``), and each agent's own weight in a stack of
        agents (``envs.agents_env``), set between collection rounds.

        Parameters
        ----------
        weight : float or sequence of floats or tensor
            Reward per % of valve travel, ``>= 0`` and finite: one for every env priced, or one per
            env priced (``(B,)``, or the length of ``envs``). Held in float64, as the config's
            weights are: pass Python floats or float64 (a float32 ``0.05`` is another number,
            ``0.05000000075``).
        envs : slice, optional
            The envs to price (one agent's slice of a stack, ``training.agents``); the others keep
            their price. All envs if None.

        Raises
        ------
        RuntimeError
            If the env counts no wear (built with every wear weight 0 and no ``travel_budget``).
        ValueError
            For a negative or non-finite weight, or one of the wrong size.
        """
        if self._wear is None:
            raise RuntimeError("set_travel_weight: this env counts no wear (every reward.*_weight is 0 and "
                               "reward.travel_budget is null); build it with a weight or a budget")
        B = self.batch_size[0]
        envs = slice(None) if envs is None else envs
        n = len(range(B)[envs])
        w = torch.as_tensor(weight, dtype=torch.float64).to(self.device).reshape(-1)
        if w.numel() not in (1, n):
            raise ValueError(f"set_travel_weight: one weight or one per env priced ({n} of B = {B}), got {w.numel()}")
        if not bool(torch.isfinite(w).all()) or bool((w < 0).any()):
            raise ValueError(f"set_travel_weight: weights must be >= 0 and finite, got {w.tolist()}")
        row = self._wear_row.expand(B, 3).clone()  # the reversal and |du| prices stay the config's
        row[envs, 0] = w
        self._wear_row = row

    @property
    def travel_weight(self) -> torch.Tensor:
        """The travel price of each env, ``(B,)`` float64 (reward per % of valve travel)."""
        return self._wear_row.expand(self.batch_size[0], 3)[:, 0]

    # ------------------------------------------------------------------ specs
    def _make_spec(self) -> None:
        B = self.batch_size
        f32 = torch.float32
        wear = {key: Unbounded(shape=(*B, 1), dtype=f32, device=self.device)
                for key in (WEAR_KEYS if self._wear is not None else ())}
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*B, self.observer.width), dtype=f32, device=self.device),
            reference=Unbounded(shape=(*B, 1), dtype=f32, device=self.device),
            valve_position=(Bounded(0.0, 100.0, shape=(*B, 1), dtype=f32, device=self.device) if self.plant.clip
                            else Unbounded(shape=(*B, 1), dtype=f32, device=self.device)),
            plant_params=Unbounded(shape=(*B, 3), dtype=f32, device=self.device),  # L, fS, fD
            **wear,
            shape=B,
        )
        self.action_spec = self.command_map.spec((*B, 1), device=self.device, dtype=f32)
        self.reward_spec = Unbounded(shape=(*B, 1), dtype=f32, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, shape=(*B, 1), dtype=torch.bool, device=self.device),
            shape=B,
        )

    def _set_seed(self, seed: int | None) -> None:
        rng = torch.Generator(device=self.device)
        rng.manual_seed(int(seed) if seed is not None else int(torch.empty((), dtype=torch.int64).random_()))
        self.rng = rng

    # ------------------------------------------------------------------ signals
    def _disturbance_at(self, offset: int, K: int):
        if not self._drawn:  # no noise configured: skip the per-env step indices
            return None, None, None
        steps = self.t_step[:, None] * self.substeps + offset + torch.arange(K, device=self.device)
        return self.disturbances.at(self._drawn, steps, self.sim_dt)

    def _seen(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Flow and error the agent sees at the current sample instant, ``(B,)`` each."""
        d_ref, _, d_out = self._disturbance_at(0, 1)
        y = self.engine.y_now() + (0.0 if d_out is None else d_out[:, 0])
        r_seen = self.reference + (0.0 if d_ref is None else d_ref[:, 0])
        # A dict, not attributes: EnvBase is an nn.Module, whose __setattr__ costs ~10 us a call.
        self._seen_now["y"], self._seen_now["e"] = y, r_seen - y
        return y, self._seen_now["e"]

    @property
    def _last_y(self) -> torch.Tensor:
        """Flow the agent saw at the last sample instant (with output noise), ``(B,)`` float64."""
        return self._seen_now["y"]

    @property
    def _last_e(self) -> torch.Tensor:
        """Error the agent saw at the last sample instant, ``(B,)`` float64."""
        return self._seen_now["e"]

    def _observe(self, y: torch.Tensor, e: torch.Tensor, **extra: torch.Tensor) -> TensorDict:
        """The observation entries for seen flow ``y`` and error ``e``, plus ``extra`` entries."""
        return TensorDict(
            {
                "observation": self.observer.observe(y, e, self._error_integral(), self.engine.x).to(torch.float32),
                "reference": self._reference_f32,
                "valve_position": self.engine.x[:, None].to(torch.float32),
                "plant_params": self.params,
                **extra,
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _error_integral(self) -> torch.Tensor:
        """The observed ``int e``, ``(B,)``: the loop's integrator state, or the forward-Euler sum."""
        return self._seen_now["int_e"] if self._euler else self.engine.c[:, 0]

    # ------------------------------------------------------------------ reset / step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.batch_size[0]
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys() and self._drawn_all:
            mask = tensordict.get("_reset").reshape(B).to(self.device)
        n_new = B if mask is None else int(mask.sum())
        ref, y0, drawn = self._draw_episodes(n_new, mask)
        if self._rest_cap is not None:  # at rest at most at the valve's travel (the reference as drawn)
            y0 = torch.minimum(y0, self._rest_cap if mask is None else self._rest_cap[mask])
        if mask is None:  # the first reset is always a full one: every env needs its draws
            self.reference, self.t_step = ref, torch.zeros_like(self.t_step)
            self._drawn = drawn
            self._drawn_all = True
            self._engine_reset(self.engine, y0, ref)  # y0: the rest flow, or the output bias
        else:
            self.reference = self.reference.masked_scatter(mask, ref)
            self.t_step = torch.where(mask, 0, self.t_step)
            for key, v in drawn.items():
                self._drawn[key][mask] = v
            full_y0 = torch.zeros(B, dtype=torch.float64, device=self.device).masked_scatter(mask, y0)
            self._engine_reset(self.engine, full_y0, self.reference, mask=mask)
        if self._euler:
            int_e = self._seen_now["int_e"]
            self._seen_now["int_e"] = torch.zeros_like(int_e) if mask is None else torch.where(mask, 0.0, int_e)
        self._reference_f32 = self.reference[:, None].to(torch.float32)  # constant over an episode
        false = torch.zeros(*self.batch_size, 1, dtype=torch.bool, device=self.device)
        y, e = self._seen()
        # The policy's memory starts at rest: the loop's command at rest, the flow seen now
        self.observer.reset(y, self.engine.u, mask)
        self.action_map.reset(self.engine.u, mask)
        extra = {}
        if self._wear is not None:
            self._wear.reset(self.engine.x, self.engine.u, mask)
            extra = {key: torch.zeros(B, 1, dtype=torch.float32, device=self.device) for key in WEAR_KEYS}
        return self._observe(y, e, done=false, terminated=false.clone(), truncated=false.clone(), **extra)

    def _draw_episodes(self, n: int, mask: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """The reset's random draws for the ``n`` envs being reset (those of ``mask``; all if None).

        ``(reference, y0, disturbance tables)``, in the order they are drawn from ``self.rng``. A
        subclass may draw them elsewhere (``envs.agents_env``: one generator per agent's envs).
        """
        kw = dict(base=self.reference_base, high=self.reference_high, device=self.device)
        ref = random_levels(self.rng, n, **kw)
        y0 = random_levels(self.rng, n, **kw)
        drawn = self.disturbances.draw(self.rng, n, self._noise_len, self.sim_dt, device=self.device)
        return ref, y0, drawn

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(self.batch_size[0])
        # Out-of-range actions are clipped to a bounded spec (affine: [-1, 1], i.e. the valve's
        # [0, 100] % under action=absolute); a NaN survives, and the engine refuses it before it
        # changes any state. The residual's PI sees the observed error integral (euler or not).
        amap = self.action_map
        u = amap.command(amap.pct(action), self._last_e, self._error_integral())
        self.command.command = u
        e_k = self._seen_now["e"] if self._euler else None  # the error at this instant, for the Euler sum
        K = self.substeps
        d_ref, d_in, d_out = self._disturbance_at(0, K)
        r_seen = self.reference[:, None].expand(-1, K)
        if d_ref is not None:
            r_seen = r_seen + d_ref
        try:
            # The wear needs the step's trace only where the valve can move between sample
            # instants: with a plant-input disturbance, or a valve that may jump to 0 at the
            # friction boundary (valve.boundary=zero; see _wear_costs)
            rec = self.engine.run(r_seen, d_in, d_out, record=self._wear_trace and (d_in is not None or self._wear_hold))
        except FloatingPointError:
            bad = torch.isnan(action).nonzero().flatten().tolist()
            if not bad:
                raise
            raise FloatingPointError(f"action: NaN in envs {bad}; the env's state is unchanged") from None
        # The step ran: the instant's flow and command go into the policy's memory
        if self.observer.has_memory:
            self.observer.record(self._last_y, u)
        if amap.has_memory:
            amap.commit(u)
        self.t_step.add_(1)  # in place: see _seen
        if e_k is not None:  # int_e[k+1] = int_e[k] + Ts e[k] (the author's Discrete-Time Integrator)
            self._seen_now["int_e"] = self._seen_now["int_e"] + self.agent_dt * e_k
        y, e = self._seen()
        r, out_of_range = reward(self.reward_cfg, y, e)
        extra = {} if self._wear is None else self._wear_costs(rec)
        if extra:
            r = r - extra.pop("cost")
        terminated = out_of_range[:, None]
        truncated = (self.t_step >= self.episode_steps)[:, None] & ~terminated
        return self._observe(y, e, reward=r[:, None].to(torch.float32), done=terminated | truncated,
                             terminated=terminated, truncated=truncated, **extra)

    def _wear_costs(self, rec) -> dict[str, torch.Tensor]:
        """The step's wear (``WEAR_KEYS``, float32 ``(B, 1)``) and its ``cost`` (float64 ``(B,)``)."""
        if rec is None:
            # No plant-input disturbance and valve.boundary=stick: the held command cannot move the valve after the sample
            # instant (|u - x| <= fS once it has stuck or slipped; plant.loop's hold), so the
            # step's u and x are their values now at every simulator step, and one step counts
            # the same travel, reversals and |du| as the whole trace (the rest adds zeros, which
            # WearCounter skips), at a fraction of the cost of recording it.
            travel, reversal, tv = self._wear.step(self.engine.u, self.engine.x)
        else:
            travel, reversal, tv = self._wear.update(rec.u, rec.x)
        # w_t travel + w_r reversals + w_c |du|, added in that order, which is how the reduction
        # (wear * row).sum(1) over 3 columns adds them (bit for bit), at about a third of its time
        # (B = 1024: ~6 us for these five operations, ~19 us for the product and the reduction).
        # Zero weights add +0. The row is (3,) or per env (B, 3): the same products either way, so
        # one weight set per env is the shared weight bit for bit.
        row = self._wear_row
        cost = (travel * row[..., 0] + reversal * row[..., 1]) + tv * row[..., 2]
        entries = torch.stack([travel, reversal, tv], 1).to(torch.float32)
        return {"cost": cost, **{key: entries[:, i:i + 1] for i, key in enumerate(WEAR_KEYS)}}
