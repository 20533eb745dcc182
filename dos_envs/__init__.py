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
# DOS-Town, the long-route benchmark (dos_envs.envs.town): the same world and rules, fixed routes instead of
# cases. Tools take it as the scenario "town" (`dos-bench --scenarios town`); "all" means the four DOS scenarios.
TOWN = "town"
TOWN_ENV_ID = "dos/Town-v0"
TOWN_NUMBER = 5  # seeds its random streams, after the four scenarios' paper numbers
from dos_envs.contract import EVAL_CASES, NUM_CASES, TRAIN_CASES  # noqa: F401  (re-exported)

for _env_id, _entry in [(env_id, entry) for env_id, _, entry in SCENARIOS.values()] + \
        [(TOWN_ENV_ID, "dos_envs.envs.town:TownEnv")]:
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry)


def scenario_name(name: str) -> str:
    """The snake_case scenario name (a key of `SCENARIOS`, or `TOWN`) of `name`, given as that name
    (`parked_cars`), the env ID (`dos/ParkedCars-v0`, also with the `dos_envs:` prefix) or the ID's name
    (`ParkedCars`); case and underscores do not matter. Raises ValueError listing the valid names."""

    def key(text: str) -> str:
        short = re.sub(r"-v\d+$", "", str(text).strip().rpartition(":")[2].rpartition("/")[2])
        return short.replace("_", "").lower()

    ids = {n: env_id for n, (env_id, _, _) in SCENARIOS.items()} | {TOWN: TOWN_ENV_ID}
    names = {key(n): n for n in ids} | {key(env_id): n for n, env_id in ids.items()}
    if isinstance(name, str) and key(name) in names:
        return names[key(name)]
    valid = ", ".join(f"{n} ({env_id})" for n, env_id in ids.items())
    raise ValueError(f"unknown scenario {name!r}; valid: {valid}")


def env_id(scenario: str) -> str:
    """The Gymnasium ID of a scenario name (a key of `SCENARIOS`, or `TOWN`)."""
    return TOWN_ENV_ID if scenario == TOWN else SCENARIOS[scenario][0]


def scenario_number(scenario: str) -> int:
    """The paper's number of a scenario (#1..#4), `TOWN_NUMBER` for the town."""
    return TOWN_NUMBER if scenario == TOWN else SCENARIOS[scenario][1]
