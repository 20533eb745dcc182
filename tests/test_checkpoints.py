"""Safe checkpoints: only tensors and plain data, read with weights_only=True; one that needs pickled objects is
refused with why and how to convert it; the trusted upgrade path converts an older resume checkpoint; the shipped
checkpoint holds the weights it held before and drives as it did."""
from __future__ import annotations

import hashlib
import random

import gymnasium as gym
import numpy as np
import pytest
import torch

import dos_envs  # noqa: F401 - registers the envs
from reasonnet_agent import ReasonNet, get_config
from reasonnet_agent.checkpoint import CheckpointError, load_model, main, model_state, read_checkpoint, save_checkpoint

UNPICKLED: list[str] = []  # what unpickling a `Payload` ran


def record_unpickling(tag: str) -> str:
    UNPICKLED.append(tag)
    return tag


class Payload:
    """An object whose unpickling calls a function, as a malicious checkpoint's would call `os.system`."""

    def __reduce__(self):
        return record_unpickling, ("ran",)


def tiny_state() -> dict:
    cfg = get_config("tiny")
    return {**model_state(ReasonNet(cfg, stage=1), cfg, {}, 1), "train_config": {}, "dataset": {}}


def test_a_checkpoint_holding_a_pickled_object_is_refused_saying_why_and_how_to_convert_it(tmp_path):
    path = tmp_path / "downloaded.pt"
    torch.save({"format": 1, **tiny_state(), "extra": Payload()}, path)  # a file save_checkpoint would not write
    for load in (read_checkpoint, load_model):
        with pytest.raises(CheckpointError) as e:
            load(path)
        message = str(e.value)
        assert f"refusing to load {path}" in message and "record_unpickling" in message
        assert "would have to unpickle arbitrary objects, which can run any code" in message
        assert f"python -m reasonnet_agent.checkpoint upgrade {path} NEW.pt" in message
    assert UNPICKLED == []  # refused before anything in it was called


def test_save_checkpoint_writes_numpy_values_as_plain_data_and_refuses_any_other_object(tmp_path):
    path = tmp_path / "model.pt"
    with pytest.raises(CheckpointError, match=r"cannot write .*model.pt: state.extra.held\[1\] is a "
                                              r"test_checkpoints.Payload, not a tensor or plain data"):
        save_checkpoint(path, {**tiny_state(), "extra": {"held": [1, Payload()]}})
    assert not path.exists()
    save_checkpoint(path, {**tiny_state(), "extra": {"array": np.arange(3), "scalar": np.float32(0.5)}})
    extra = torch.load(path, weights_only=True)["extra"]
    assert extra == {"array": [0, 1, 2], "scalar": 0.5} and type(extra["scalar"]) is float


def test_the_upgrade_converts_a_trusted_older_resume_checkpoint_with_its_numpy_random_state(tmp_path, capsys):
    # what dos-train's checkpoints/last.pt held before: the numpy random state as a pickled array
    rng = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    old, new = tmp_path / "last.pt", tmp_path / "last_safe.pt"
    state = tiny_state()
    torch.save({"format": 1, **state, "rng": rng}, old)
    with pytest.raises(CheckpointError, match=r"refusing to load .*last.pt: it holds pickled Python objects \(.*numpy.ndarray"):
        read_checkpoint(old)
    assert main(["upgrade", str(old), str(new)]) == 0
    assert "loads with weights_only=True" in capsys.readouterr().out
    upgraded = read_checkpoint(new)
    assert all(torch.equal(upgraded["model"][k], v) for k, v in state["model"].items())
    expected = np.random.rand(5)  # the stream after the recorded state
    np.random.set_state(upgraded["rng"]["numpy"])  # as Run._resume restores it
    assert np.array_equal(np.random.rand(5), expected)
    with pytest.raises(SystemExit) as e:
        main(["upgrade", str(tmp_path / "missing.pt"), str(new)])
    assert e.value.code == 2 and "no checkpoint at" in capsys.readouterr().err


# SHA-256 of the tensors of the checkpoint that shipped before checkpoints were safe (17492cb:checkpoints/cpu.pt,
# loaded with weights_only=False), and its first 12 actions on ParkedCars case 5
OLD_WEIGHTS = "b2703558a84a07e6d1393740846f96933f95f71c2adf0a0baa73da4ccef6c016"
OLD_ACTIONS = [
    [0.1834668517112732, 0.0026934752240777016], [0.165921151638031, 0.002905844012275338],
    [0.1756003499031067, 0.0019592703320086002], [0.15255388617515564, 0.0007319423602893949],
    [0.14641408622264862, 0.0007869548862800002], [0.1467093825340271, -0.0013607402797788382],
    [0.12596207857131958, -0.00044212283683009446], [0.1249186098575592, -0.00048220562166534364],
    [0.12679409980773926, -0.0007161744870245457], [0.11399028450250626, -0.000659436103887856],
    [0.103007473051548, -0.0009918962605297565], [0.09743313491344452, -0.0009016755502671003],
]


def weights_digest(state_dict: dict[str, torch.Tensor]) -> str:
    digest = hashlib.sha256()
    for name in sorted(state_dict):
        tensor = state_dict[name]
        digest.update(f"{name} {tensor.dtype} {tuple(tensor.shape)}\n".encode())
        digest.update(tensor.contiguous().numpy().tobytes())
    return digest.hexdigest()


def test_the_shipped_checkpoint_loads_safely_with_the_old_weights_and_drives_as_the_old_one_did():
    """The weights are compared bit for bit; the actions to 1e-6, since another CPU type may round the same
    weights' arithmetic differently (on the machine that recorded them they are equal bit for bit)."""
    from reasonnet_agent.agent import DEFAULT_CHECKPOINT, ReasonNetAgent

    assert weights_digest(read_checkpoint(DEFAULT_CHECKPOINT)["model"]) == OLD_WEIGHTS
    agent = ReasonNetAgent()  # the shipped checkpoint, from package data
    env = gym.make("dos/ParkedCars-v0", config=ReasonNetAgent.env_config_for(DEFAULT_CHECKPOINT))
    obs, _ = env.reset(options={"case": 5})
    agent.reset()
    actions = []
    for _ in OLD_ACTIONS:
        actions.append(agent.act(obs, {}))
        obs, *_ = env.step(actions[-1])
    np.testing.assert_allclose(np.array(actions), np.array(OLD_ACTIONS, dtype=np.float32), rtol=0, atol=1e-6)
