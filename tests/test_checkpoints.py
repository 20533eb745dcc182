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


# SHA-256 of the tensors of the shipped checkpoint (reasonnet_agent/weights/cpu.pt, trained by the README's commands),
# and its first 12 actions on ParkedCars case 5: a regression pin of the file and of the code that drives it
SHIPPED_WEIGHTS = "9a3fe2c2eba9470f86c78052b97dee6b5a7623548e5ebd802e73151000c47952"
SHIPPED_ACTIONS = [
    [0.10270800441503525, -0.00015101450844667852], [0.06857197731733322, -0.0011101377895101905],
    [0.07329618185758591, -0.00019976160547230393], [0.06853555887937546, 5.183018947718665e-05],
    [0.04961824044585228, 0.00016089435666799545], [0.01789366453886032, -0.00014572795771528035],
    [0.03169572725892067, -0.00032686637132428586], [0.04078042134642601, -0.0007033898727968335],
    [0.03506309539079666, -0.00037971645360812545], [0.014455527998507023, -0.0003087415243498981],
    [0.013387388549745083, -0.0006890505901537836], [0.026616033166646957, 0.0007492662407457829],
]


def weights_digest(state_dict: dict[str, torch.Tensor]) -> str:
    digest = hashlib.sha256()
    for name in sorted(state_dict):
        tensor = state_dict[name]
        digest.update(f"{name} {tensor.dtype} {tuple(tensor.shape)}\n".encode())
        digest.update(tensor.contiguous().numpy().tobytes())
    return digest.hexdigest()


def test_the_shipped_checkpoint_loads_safely_and_drives_as_recorded():
    """The weights are compared bit for bit; the actions to 1e-5, since another CPU type may round the same
    weights' arithmetic differently (on the machine that recorded them they are equal bit for bit; an AMD EPYC
    host differed by up to 1.1e-6 over the 12 steps, from the commit that recorded them on)."""
    from reasonnet_agent.agent import DEFAULT_CHECKPOINT, ReasonNetAgent

    assert weights_digest(read_checkpoint(DEFAULT_CHECKPOINT)["model"]) == SHIPPED_WEIGHTS
    agent = ReasonNetAgent()  # the shipped checkpoint, from package data
    env = gym.make("dos/ParkedCars-v0", config=ReasonNetAgent.env_config_for(DEFAULT_CHECKPOINT))
    obs, _ = env.reset(options={"case": 5})
    agent.reset()
    actions = []
    for _ in SHIPPED_ACTIONS:
        actions.append(agent.act(obs, {}))
        obs, *_ = env.step(actions[-1])
    np.testing.assert_allclose(np.array(actions), np.array(SHIPPED_ACTIONS, dtype=np.float32), rtol=0, atol=1e-5)
