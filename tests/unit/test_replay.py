"""The checkpoint's replay buffer (``training.replay.dump_replay`` / ``load_replay``): a restored
buffer goes on as the original would, checked against the original itself, written and drawn in
step (first in, first out after a wrap; a sampler without replacement finishing its pass)."""

from __future__ import annotations

import io

import torch
from tensordict import TensorDict

from valve_torchrl.training.replay import dump_replay, load_replay, make_replay_buffer

RANDOM = {"_target_": "torchrl.data.RandomSampler"}
WITHOUT = {"_target_": "torchrl.data.replay_buffers.samplers.SamplerWithoutReplacement"}


def _items(a: int, b: int) -> TensorDict:
    return TensorDict({"x": torch.arange(a, b, dtype=torch.float32)[:, None]}, batch_size=[b - a])


def _through_a_checkpoint(dumped: dict) -> dict:
    """As a checkpoint stores and loads it (torch.save, then torch.load(weights_only=True))."""
    buf = io.BytesIO()
    torch.save(dumped, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=True)


def test_a_wrapped_buffer_overwrites_its_oldest_slot_after_a_restore():
    original = make_replay_buffer(5, RANDOM)
    original.extend(_items(0, 7))  # slots hold 5, 6, 2, 3, 4: the next write goes to slot 2
    restored = make_replay_buffer(5, RANDOM)
    load_replay(restored, _through_a_checkpoint(dump_replay(original)))
    for rb in (original, restored):
        rb.extend(_items(7, 9))
    slots = [rb.storage[torch.arange(5)]["x"][:, 0].tolist() for rb in (original, restored)]
    assert slots[0] == [5.0, 6.0, 7.0, 8.0, 4.0]  # by hand: 7 and 8 replace 2 and 3, the oldest
    assert slots[1] == slots[0]


def test_a_sampler_without_replacement_finishes_its_pass_after_a_restore():
    torch.manual_seed(0)
    original = make_replay_buffer(8, WITHOUT)
    original.extend(_items(0, 8))
    first = original.sample(4)["x"][:, 0].tolist()
    restored = make_replay_buffer(8, WITHOUT)
    load_replay(restored, _through_a_checkpoint(dump_replay(original)))
    state = torch.get_rng_state()
    rest = original.sample(4)["x"][:, 0].tolist()
    torch.set_rng_state(state)
    assert restored.sample(4)["x"][:, 0].tolist() == rest
    assert sorted(first + rest) == [float(i) for i in range(8)]  # one pass: each item once


def test_a_checkpoint_without_the_writers_state_loads_as_written_in_order():
    original = make_replay_buffer(5, RANDOM)
    original.extend(_items(0, 3))
    dumped = dump_replay(original)
    old = {"size": dumped["size"], "data": dumped["data"]}  # a checkpoint of an earlier version
    restored = make_replay_buffer(5, RANDOM)
    load_replay(restored, old)
    assert restored.writer.state_dict()["_cursor"] == 3 and len(restored) == 3
