"""The fenced fast paths (``agents.fast_path``) against their public equivalents, bit for bit.

``agent.fast_path=false`` swaps every private-API shortcut of the update for the public call it
stands in for: ``FusedAdamStep`` for ``Adam.step``, ``FusedSoftUpdate`` for TorchRL's
``SoftUpdate``, ``clip_grad_norms_`` for ``clip_grad_norm_`` per network, and one ``rb.sample``
per block of updates for one per update. The references here are those public calls. A torch
upgrade must pass this file before its release joins ``fast_path.TESTED_TORCH``.
"""

import copy
import csv

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.objectives import SoftUpdate

from valve_torchrl.agents.builder import DDPG_KEYS, Agent, make_update
from valve_torchrl.agents.ddpg import make_actor, make_critic, make_loss
from valve_torchrl.agents.fast_path import TESTED_TORCH, FusedSoftUpdate, fast_path_enabled
from valve_torchrl.checkpoint import load_checkpoint
from valve_torchrl.envs.valve_env import ValveEnv
from valve_torchrl.training.curriculum import run_training
from valve_torchrl.training.replay import replay_updates

SPEC = ValveEnv(batch_size=[1]).action_spec_unbatched


def _transitions(n: int, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        "observation": torch.randn(n, 3, generator=g), "action": torch.rand(n, 1, generator=g) * 2 - 1,
        ("next", "observation"): torch.randn(n, 3, generator=g), ("next", "reward"): torch.randn(n, 1, generator=g),
        ("next", "done"): torch.zeros(n, 1, dtype=torch.bool), ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
    }, [n])


def _agent(fast: bool) -> Agent:
    torch.manual_seed(0)
    actor, critic = make_actor(SPEC, [3], "tanh"), make_critic([50, 25], 25)
    loss, target_updater = make_loss(actor, critic, 0.9, 1e-3, fast_path=fast)
    ap, cp = list(loss.actor_network_params.values(True, True)), list(loss.value_network_params.values(True, True))
    optim = torch.optim.Adam([{"params": ap, "lr": 1e-3}, {"params": cp, "lr": 1e-2}], fused=True)
    return Agent(actor=actor, policy=actor, noise=None, loss=loss, target_updater=target_updater, optim=optim,
                 param_groups=[ap, cp], in_keys=DDPG_KEYS, loss_names=("loss_actor", "loss_value"), fast_path=fast)


def test_the_soft_updates_agree_bit_for_bit():
    torch.manual_seed(0)
    loss, fused = make_loss(make_actor(SPEC, [3], "tanh"), make_critic([50, 25], 25), 0.9, 1e-3)
    assert isinstance(fused, FusedSoftUpdate)
    twin = copy.deepcopy(loss)
    public = SoftUpdate(twin, tau=1e-3)
    for _ in range(4):  # move the sources, then both updaters
        for module in (loss, twin):
            with torch.no_grad():
                for p in module.parameters():
                    p.add_(0.01)
        fused.step()
        public.step()
    for k, v in loss.state_dict().items():
        torch.testing.assert_close(v, twin.state_dict()[k], rtol=0, atol=0, msg=k)


@pytest.mark.parametrize("compile", [False, pytest.param(True, marks=pytest.mark.slow)])  # compiling: ~10 s
def test_fast_and_public_updates_agree_bit_for_bit(compile):
    """Adam's fused kernel, the fused soft update and the one-pass clipping, against Adam.step,
    SoftUpdate and clip_grad_norm_, over updates whose gradients are clipped (lr large)."""
    params, losses = {}, {}
    for fast in (True, False):
        agent = _agent(fast)
        update = make_update(agent, 1.0, compile)
        out = [update(*(_transitions(64, seed=i).get(k) for k in DDPG_KEYS)) for i in range(5)]
        if fast:
            assert update.stepper.short_steps == 4  # Adam's own first step, then the short way
        params[fast] = torch.cat([t.detach().flatten() for t in agent.loss.state_dict().values()])
        losses[fast] = torch.stack([torch.stack(o) for o in out])
    torch.testing.assert_close(params[True], params[False], rtol=0, atol=0)
    torch.testing.assert_close(losses[True], losses[False], rtol=0, atol=0)


def test_a_block_draw_is_the_draws_of_its_updates():
    """``rb.sample(n * b)`` viewed as n batches is n calls of ``rb.sample(b)``: one randint stream."""
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), sampler=RandomSampler())
    rb.extend(_transitions(500))
    seen = {True: [], False: []}
    for blocks, batches in seen.items():
        torch.manual_seed(3)
        for _ in replay_updates(rb, lambda *t, out=batches: out.append(t[0].clone()) or (), 7, 64, DDPG_KEYS,
                                blocks=blocks):
            pass
    seen = {blocks: torch.stack(batches) for blocks, batches in seen.items()}
    assert seen[True].shape == (7, 64, 3)
    torch.testing.assert_close(seen[True], seen[False], rtol=0, atol=0)


def test_a_stateful_sampler_is_drawn_once_per_update_and_gets_its_priorities():
    """Any other Sampler is called per update; one that takes priorities gets each batch's TD errors."""

    class RecordingSampler(RandomSampler):  # stands in for PrioritizedSampler (not built in this torchrl)
        def __init__(self):
            self.calls, self.priorities = [], []

        def sample(self, storage, batch_size):
            index, info = super().sample(storage, batch_size)
            self.calls.append(batch_size)
            return index, {**info, "priority_weight": torch.ones(batch_size)}

        def update_priority(self, index, priority, *, storage=None):
            self.priorities.append((index.clone(), priority.clone()))

    sampler = RecordingSampler()
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), sampler=sampler)
    rb.extend(_transitions(300))
    agent = _agent(True)
    update = make_update(agent, 1.0, False, extra_keys=("priority_weight",), td_error=True)
    out = list(replay_updates(rb, update, 3, 64, DDPG_KEYS))
    assert sampler.calls == [64, 64, 64] and len(out) == 3 and all(len(o) == 2 for o in out)
    assert len(sampler.priorities) == 3
    index, priority = sampler.priorities[0]
    assert index.shape == (64,) and priority.shape == (64,) and bool((priority >= 0).all())


def test_the_version_guard():
    assert fast_path_enabled(False) is False
    assert fast_path_enabled(True, f"{TESTED_TORCH[0]}.0+cpu") is True
    with pytest.warns(RuntimeWarning, match=r"agent.fast_path: torch 9.99 is not among"):
        assert fast_path_enabled(True, "9.99.0") is False


TINY = ["grade=I_1", "train.episodes=20", "env.num_envs=10", "agent.compile=false", "train.progress=false",
        "train.validate_every=10", "train.checkpoint_every=10", "logger=none"]


def _rows(path):
    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def test_training_on_the_public_path_gives_the_same_run(app_cfg, tmp_path):
    """A whole stage, agent.fast_path=true against false: the same episodes, the same networks."""
    for fast in ("true", "false"):  # one round of 10 episodes: 1500 frames, 375 updates
        run_training(app_cfg("train", [*TINY, "train.episodes=10", f"agent.fast_path={fast}"]), tmp_path / fast)
    assert _rows(tmp_path / "true" / "metrics.csv") == _rows(tmp_path / "false" / "metrics.csv")
    a, b = (load_checkpoint(tmp_path / d / "checkpoint.pt") for d in ("true", "false"))
    for k, v in a["loss"].items():
        assert torch.equal(v, b["loss"][k]), k
    assert a["counters"]["updates"] > 0
