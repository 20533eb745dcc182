"""DOS: Driving in Occlusion Simulation, the ReasonNet paper's occlusion benchmark on highway-env.

Importing this package registers the four scenario IDs with Gymnasium. `gym.make("dos_envs:dos/ParkedCars-v0")`
imports it on demand.
"""
import re

from gymnasium.envs.registration import register, registry

# scenario name -> (Gymnasium ID, paper number, entry point)
SCENARIOS: dict[str, tuple[str, int, str]] = {
    "parked_cars": ("dos/ParkedCars-v0", 1, "dos_envs.envs.parked_cars:ParkedCarsEnv"),
    "sudden_brake": ("dos/SuddenBrake-v0", 2, "dos_envs.envs.sudden_brake:SuddenBrakeEnv"),
    "left_turn": ("dos/LeftTurn-v0", 3, "dos_envs.envs.left_turn:LeftTurnEnv"),
    "red_light_runner": ("dos/RedLightRunner-v0", 4, "dos_envs.envs.red_light_runner:RedLightRunnerEnv"),
}
ENV_IDS: list[str] = [env_id for env_id, _, _ in SCENARIOS.values()]
from dos_envs.contract import EVAL_CASES, NUM_CASES, TRAIN_CASES  # noqa: F401  (re-exported)

for _env_id, _, _entry in SCENARIOS.values():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry)


def scenario_name(name: str) -> str:
    """The snake_case scenario name (a key of `SCENARIOS`) of `name`, given as that name (`parked_cars`), the
    env ID (`dos/ParkedCars-v0`, also with the `dos_envs:` prefix) or the ID's name (`ParkedCars`); case and
    underscores do not matter. Raises ValueError listing the valid names."""

    def key(text: str) -> str:
        short = re.sub(r"-v\d+$", "", str(text).strip().rpartition(":")[2].rpartition("/")[2])
        return short.replace("_", "").lower()

    names = {key(n): n for n in SCENARIOS} | {key(env_id): n for n, (env_id, _, _) in SCENARIOS.items()}
    if isinstance(name, str) and key(name) in names:
        return names[key(name)]
    valid = ", ".join(f"{n} ({env_id})" for n, (env_id, _, _) in SCENARIOS.items())
    raise ValueError(f"unknown scenario {name!r}; valid: {valid}")
